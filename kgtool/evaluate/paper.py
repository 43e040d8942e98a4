"""The MJOLNIR paper's own results, typed in for the report's "paper" rows.

Source: Qiu, Pal, Christensen, "Learning hierarchical relationships for object-goal navigation", CoRL 2020,
Tables 1, 2 and 3 (as summarised in the project's reference sheet ``shared/paper/mjolnir-facts.md``). These
numbers were MEASURED ON AI2-THOR, not on kgtool's scenes: the report prints them beside ours only as a
reference point, always labelled so.

Values are percentages (SR, SPL). Keys are kgtool model names where kgtool has the model
(``random``, ``mjolnir-o``, ``mjolnir-o-no-g``, ``mjolnir-o-w``, ``mjolnir-r``), display names otherwise.
"""

from __future__ import annotations

PAPER_SOURCE = "Qiu, Pal, Christensen, CoRL 2020 (Tables 1-3), measured on AI2-THOR, not on our scenes"

#: display names of the paper's rows
PAPER_NAMES: dict[str, str] = {
    "random": "Random",
    "baseline": "Baseline (Zhu et al.)",
    "scene-priors": "Scene Prior (Yang et al.)",
    "savn": "SAVN (Wortsman et al.)",
    "mjolnir-r": "MJOLNIR-r",
    "mjolnir-o": "MJOLNIR-o",
    "mjolnir-o-no-g": "MJOLNIR-o (no_g)",
    "mjolnir-o-w": "MJOLNIR-o (w)",
}

#: Table 1, unseen test floorplans: (SR L>=1, SPL L>=1, SR L>=5, SPL L>=5)
TABLE1: dict[str, tuple[float, float, float, float]] = {
    "random": (11.2, 5.1, 1.1, 0.50),
    "baseline": (35.0, 10.3, 25.0, 10.5),
    "scene-priors": (35.4, 10.9, 23.8, 10.7),
    "savn": (35.7, 9.3, 23.9, 9.4),
    "mjolnir-r": (54.8, 19.2, 41.7, 18.9),
    "mjolnir-o": (65.3, 21.1, 50.0, 20.9),
}

#: Table 2, per room type (L>=1): {model: {room: (SR, SPL)}}; "average" is the paper's mean of the rooms
TABLE2: dict[str, dict[str, tuple[float, float]]] = {
    "baseline": {"bathroom": (53.2, 13.4), "bedroom": (28.8, 9.0), "kitchen": (32.4, 10.9),
                 "living_room": (35.2, 10.0), "average": (37.4, 10.8)},
    "scene-priors": {"bathroom": (41.6, 13.3), "bedroom": (33.6, 10.4), "kitchen": (26.4, 9.1),
                    "living_room": (36.0, 9.9), "average": (34.4, 10.7)},
    "savn": {"bathroom": (47.6, 14.6), "bedroom": (21.6, 6.7), "kitchen": (34.8, 8.3),
             "living_room": (40.0, 9.0), "average": (36.9, 9.7)},
    "mjolnir-r": {"bathroom": (72.8, 24.3), "bedroom": (41.2, 16.9), "kitchen": (56.4, 21.2),
                  "living_room": (50.8, 15.9), "average": (55.3, 19.6)},
    "mjolnir-o": {"bathroom": (82.4, 25.1), "bedroom": (43.2, 14.4), "kitchen": (74.8, 22.9),
                  "living_room": (50.0, 17.9), "average": (62.6, 20.1)},
}

#: Table 3, ablations: {(stop rule, model): ((SR, SPL) L>=1, (SR, SPL) L>=5)}
TABLE3: dict[tuple[str, str], tuple[tuple[float, float], tuple[float, float]]] = {
    ("sampled", "mjolnir-r"): ((54.8, 19.2), (41.7, 18.9)),
    ("sampled", "mjolnir-o"): ((65.3, 21.1), (50.0, 20.9)),
    ("sampled", "mjolnir-o-no-g"): ((59.0, 16.6), (41.0, 16.9)),
    ("sampled", "mjolnir-o-w"): ((64.7, 21.6), (46.4, 20.6)),
    ("sampled+env", "savn"): ((54.4, 35.55), (37.87, 23.47)),
    ("sampled+env", "mjolnir-o"): ((83.1, 53.9), (71.6, 36.9)),
}

#: the paper's room order in Table 2
ROOM_ORDER: tuple[str, ...] = ("bathroom", "bedroom", "kitchen", "living_room")

#: models that are ablations of MJOLNIR-o (Table 3)
ABLATIONS: tuple[str, ...] = ("mjolnir-o-no-g", "mjolnir-o-w")

#: the convergence figure (section 4): training-floorplan against test SR during training, by model
CONVERGENCE: dict[str, str] = {
    "scene-priors": "about 90 % on training vs 35 % on test floorplans (gap about +55 pp: overfits)",
    "mjolnir-o": "training and test SR rise together within 5M episodes, then saturate (no overfitting)",
    "mjolnir-r": "training and test SR rise together within 5M episodes, then saturate (no overfitting)",
}

"""The bundled DEMO corpus: synthetic indoor-scene relationships in Visual Genome's JSON schema.

This is not Visual Genome. It is written by :func:`write_demo_corpus` (deterministic for a seed) so that
``kgtool build-graph`` works out of the box and shows every mapping rule at work: VG-style name variety
(plurals, capitals, multi-word names, synonyms covered by the demo alias files, synsets, names that map to
no type), VG's mixed schemas (``name`` and ``names``, upper-case predicates) and plausible relations
("toaster on counter", "pillow on bed"). The committed files in ``kgtool/data/vg/`` are its output::

    python -m kgtool.graph.demo kgtool/data/vg      # rewrite the bundled demo files

The same scene tables drive ``benchmarks/vg_generate.py``, which writes VG-sized files for benchmarking.
"""

from __future__ import annotations

import gzip
import io
import json
import random
import sys
from pathlib import Path
from typing import Any

# ---- what sits on / in what, per room: item -> receptacles it is found on, in, or next to
ROOM_ITEMS: dict[str, dict[str, tuple[str, ...]]] = {
    "kitchen": {
        "Toaster": ("CounterTop",), "CoffeeMachine": ("CounterTop",), "Microwave": ("CounterTop", "Shelf"),
        "Kettle": ("StoveBurner", "CounterTop"), "Pan": ("StoveBurner", "CounterTop", "Sink"),
        "Pot": ("StoveBurner", "CounterTop", "Shelf"), "Plate": ("TableTop", "CounterTop", "Cabinet", "Sink"),
        "Bowl": ("TableTop", "CounterTop", "Cabinet"), "Mug": ("TableTop", "CounterTop", "CoffeeMachine"),
        "Cup": ("TableTop", "CounterTop", "Shelf"), "Bread": ("CounterTop", "Plate", "TableTop"),
        "Apple": ("Bowl", "TableTop", "CounterTop", "Fridge"), "Egg": ("Fridge", "Bowl", "Pan"),
        "Tomato": ("CounterTop", "Plate", "Fridge"), "Potato": ("CounterTop", "Bowl", "Pot"),
        "Lettuce": ("Plate", "CounterTop", "Fridge"), "Knife": ("CounterTop", "Drawer", "Plate"),
        "ButterKnife": ("Plate", "Drawer"), "Fork": ("Plate", "TableTop", "Drawer"),
        "Spoon": ("Bowl", "Mug", "Drawer"), "Spatula": ("Pan", "CounterTop", "Drawer"),
        "Ladle": ("Pot", "Drawer"), "DishSponge": ("Sink", "CounterTop"), "SoapBottle": ("Sink", "CounterTop"),
        "PaperTowelRoll": ("CounterTop", "TowelHolder"), "SaltShaker": ("TableTop", "CounterTop"),
        "PepperShaker": ("TableTop", "CounterTop"), "WineBottle": ("TableTop", "CounterTop", "Fridge"),
        "Glassbottle": ("CounterTop", "Fridge"), "StoveKnob": ("StoveBurner",),
        "Sink": ("CounterTop", "Window"), "Cabinet": ("CounterTop", "Sink"), "Fridge": ("Cabinet",),
        "Chair": ("TableTop",), "LightSwitch": ("Cabinet",), "HousePlant": ("Window", "CounterTop"),
        "GarbageCan": ("CounterTop", "Sink"), "SinkBasin": ("Sink",),
    },
    "living_room": {
        "RemoteControl": ("Sofa", "TableTop", "ArmChair"), "Television": ("Shelf", "TableTop", "Drawer"),
        "Laptop": ("TableTop", "Sofa"), "Painting": ("Sofa", "Shelf"), "Vase": ("TableTop", "Shelf"),
        "Statue": ("Shelf", "TableTop"), "Pillow": ("Sofa", "ArmChair"), "Book": ("Shelf", "TableTop"),
        "Newspaper": ("TableTop", "Sofa", "Ottoman"), "Box": ("Shelf", "TableTop"),
        "FloorLamp": ("Sofa", "ArmChair"), "Lamp": ("TableTop", "Shelf"), "Ottoman": ("ArmChair", "Sofa"),
        "Footstool": ("ArmChair",), "Curtains": ("Window",), "CreditCard": ("TableTop", "Box"),
        "KeyChain": ("TableTop", "Drawer"), "Watch": ("TableTop", "Drawer"), "CellPhone": ("Sofa", "TableTop"),
        "HousePlant": ("TableTop", "Window", "Shelf"), "Candle": ("TableTop", "Shelf"),
        "WateringCan": ("HousePlant",), "Safe": ("Shelf",), "TissueBox": ("TableTop",),
        "ArmChair": ("TableTop", "Window"), "Sofa": ("Window", "TableTop"), "Drawer": ("Shelf",),
    },
    "bedroom": {
        "Pillow": ("Bed",), "Blinds": ("Window",), "DeskLamp": ("Desk", "NightStand"),
        "AlarmClock": ("NightStand", "Desk", "Dresser"), "CD": ("Shelf", "Desk", "Drawer"),
        "Book": ("Shelf", "NightStand", "Bed", "Desk"), "Laptop": ("Desk", "Bed"), "Pen": ("Desk", "Drawer"),
        "Pencil": ("Desk", "Drawer"), "TeddyBear": ("Bed", "Shelf"), "BaseballBat": ("Bed", "Desk"),
        "BasketBall": ("Bed", "Shelf"), "TennisRacket": ("Desk", "Bed"), "Boots": ("Bed", "Dresser"),
        "Cloth": ("Bed", "Dresser", "Chair"), "CellPhone": ("Bed", "NightStand"), "Mirror": ("Dresser",),
        "Poster": ("Bed", "Desk"), "NightStand": ("Bed",), "Dresser": ("Bed", "Mirror"),
        "Chair": ("Desk",), "Lamp": ("NightStand", "Dresser"), "Drawer": ("Dresser", "Desk", "NightStand"),
        "Shelf": ("Desk",), "Bed": ("Window",),
    },
    "bathroom": {
        "ToiletPaper": ("Toilet", "ToiletPaperRoll"), "ToiletPaperRoll": ("Toilet", "CounterTop"),
        "Towel": ("TowelHolder", "Bathtub", "ShowerDoor"), "HandTowel": ("TowelHolder", "Sink"),
        "TowelHolder": ("Sink", "Toilet", "ShowerDoor"), "SoapBar": ("Sink", "Bathtub", "CounterTop"),
        "SoapBottle": ("Sink", "CounterTop", "Bathtub"), "Sink": ("CounterTop", "Mirror"),
        "Mirror": ("Sink", "CounterTop"), "ShowerDoor": ("Bathtub",), "ShowerGlass": ("Bathtub",),
        "Plunger": ("Toilet",), "ScrubBrush": ("Toilet",), "SprayBottle": ("CounterTop", "Toilet"),
        "Cabinet": ("Sink", "CounterTop"), "GarbageCan": ("Toilet", "Sink"), "Candle": ("Bathtub", "CounterTop"),
        "Cloth": ("CounterTop", "Bathtub"), "Toilet": ("Bathtub", "Sink"), "SinkBasin": ("CounterTop",),
    },
}

# predicates in VG's variety; the demo relationship alias file folds them into canonical ones
ON_PREDICATES = ("on", "ON", "on top of", "sitting on", "is on", "on a", "resting on", "in", "inside", "near")
NEAR_PREDICATES = ("near", "next to", "beside", "by", "NEAR", "next to a", "against", "above", "has")

# surface names per type (weights in order); some map directly, some only through the demo alias file,
# a synset, or not at all ("flower pot" is not Pot, "cupboard" becomes Cabinet only through the alias)
NAMES: dict[str, tuple[str, ...]] = {
    "AlarmClock": ("alarm clock", "clock", "alarmclock"), "Apple": ("apple", "apples", "red apple"),
    "ArmChair": ("armchair", "arm chair", "Arm Chairs", "chair"), "BaseballBat": ("baseball bat", "bat"),
    "BasketBall": ("basketball", "basket ball", "ball"), "Bathtub": ("bathtub", "bath tub", "tub"),
    "Bed": ("bed", "Bed", "beds", "bedframe"), "Blinds": ("blinds", "blind", "window blinds"),
    "Book": ("book", "books", "novel"), "Boots": ("boots", "boot"), "Bowl": ("bowl", "bowls", "Bowl"),
    "Box": ("box", "boxes", "cardboard box"), "Bread": ("bread", "loaf of bread", "breads"),
    "ButterKnife": ("butter knife", "butterknife"), "CD": ("cd", "CDs", "compact disc"),
    "Cabinet": ("cabinet", "cabinets", "cupboard", "cupboards"), "Candle": ("candle", "candles"),
    "Cart": ("cart",), "CellPhone": ("cell phone", "cellphone", "phone", "mobile phone"),
    "Chair": ("chair", "chairs", "kitchen chair"), "Cloth": ("cloth", "rag", "cloths"),
    "CoffeeMachine": ("coffee machine", "coffee maker", "coffeemaker"),
    "CounterTop": ("counter", "countertop", "counter top", "kitchen counter", "counters"),
    "CreditCard": ("credit card", "card"), "Cup": ("cup", "cups", "tea cup"),
    "Curtains": ("curtains", "curtain", "drapes"), "Desk": ("desk", "desks", "Desk"),
    "DeskLamp": ("desk lamp", "lamp"), "DishSponge": ("sponge", "dish sponge"),
    "Drawer": ("drawer", "drawers", "Drawers"), "Dresser": ("dresser", "dressers"),
    "Egg": ("egg", "eggs"), "FloorLamp": ("floor lamp", "lamp", "standing lamp"),
    "Footstool": ("footstool", "foot stool"), "Fork": ("fork", "forks"),
    "Fridge": ("refrigerator", "fridge", "Refrigerator"), "GarbageCan": ("trash can", "garbage can", "trash bin"),
    "Glassbottle": ("glass bottle", "bottle"), "HandTowel": ("hand towel", "hand towels"),
    "HousePlant": ("plant", "house plant", "potted plant", "houseplant", "flower pot"),
    "Kettle": ("kettle", "tea kettle"), "KeyChain": ("keys", "key chain", "keychain"),
    "Knife": ("knife", "knives"), "Ladle": ("ladle",), "Lamp": ("lamp", "lamps", "table lamp"),
    "Laptop": ("laptop", "laptop computer", "Laptop"), "Lettuce": ("lettuce",),
    "LightSwitch": ("light switch", "switch"), "Microwave": ("microwave", "microwave oven"),
    "Mirror": ("mirror", "mirrors"), "Mug": ("mug", "mugs", "coffee mug"),
    "Newspaper": ("newspaper", "news paper", "paper"), "NightStand": ("nightstand", "night stand", "bedside table"),
    "Ottoman": ("ottoman",), "Painting": ("painting", "picture", "paintings", "framed picture"),
    "Pan": ("pan", "frying pan", "pans"), "PaperTowelRoll": ("paper towel roll", "paper towels"),
    "Pen": ("pen", "pens"), "Pencil": ("pencil", "pencils"), "PepperShaker": ("pepper shaker",),
    "Pillow": ("pillow", "pillows", "throw pillow"), "Plate": ("plate", "plates", "Plate", "dish"),
    "Plunger": ("plunger",), "Poster": ("poster", "posters"), "Pot": ("pot", "pots", "cooking pot"),
    "Potato": ("potato", "potatoes"), "RemoteControl": ("remote", "remote control", "remote controls"),
    "Safe": ("safe",), "SaltShaker": ("salt shaker", "saltshaker"), "ScrubBrush": ("scrub brush", "brush"),
    "Shelf": ("shelf", "shelves", "bookshelf"), "ShowerDoor": ("shower door",), "ShowerGlass": ("shower glass",),
    "Sink": ("sink", "sinks", "kitchen sink"), "SinkBasin": ("sink basin", "basin"),
    "SoapBar": ("soap", "bar of soap", "soap bar"), "SoapBottle": ("soap bottle", "soap dispenser"),
    "Sofa": ("couch", "sofa", "couches"), "Spatula": ("spatula",), "Spoon": ("spoon", "spoons"),
    "SprayBottle": ("spray bottle",), "Statue": ("statue", "figurine", "statues"),
    "StoveBurner": ("stove", "burner", "stove top", "stove burner"), "StoveKnob": ("knob", "stove knob", "knobs"),
    "TableTop": ("table", "coffee table", "dining table", "tables", "table top"),
    "TeddyBear": ("teddy bear", "stuffed animal", "teddy bears"),
    "Television": ("tv", "television", "TV", "television set"), "TennisRacket": ("tennis racket", "racket"),
    "TissueBox": ("tissue box", "tissues"), "Toaster": ("toaster", "Toaster", "toasters"),
    "Toilet": ("toilet", "toilet bowl"), "ToiletPaper": ("toilet paper",),
    "ToiletPaperRoll": ("toilet paper roll", "roll of toilet paper"), "Tomato": ("tomato", "tomatoes"),
    "Towel": ("towel", "towels", "bath towel"), "TowelHolder": ("towel rack", "towel holder", "towel bar"),
    "Vase": ("vase", "vases", "flower vase"), "Watch": ("watch", "wrist watch"),
    "WateringCan": ("watering can",), "Window": ("window", "windows", "Window"),
    "WineBottle": ("wine bottle", "bottle of wine", "wine bottles"),
}
# VG-style synsets for the names that have one (VG v1.2 and later carry them); the lemma of the synset is
# what the synset rule matches
SYNSETS: dict[str, str] = {
    "bedside table": "night_stand.n.01", "couch": "sofa.n.01", "drapes": "curtain.n.01",
    "refrigerator": "electric_refrigerator.n.01", "picture": "painting.n.01", "rag": "cloth.n.01",
    "tub": "bathtub.n.01", "novel": "book.n.01", "figurine": "statue.n.01", "stuffed animal": "teddy.n.01",
}
# objects of indoor photos that are not vocabulary types (most of Visual Genome is like this)
OTHER_NAMES = ("wall", "floor", "man", "woman", "shirt", "light", "ceiling", "door", "rug", "carpet", "tile",
               "handle", "shadow", "picture frame", "outlet", "wire", "cord", "person", "hand", "logo",
               "sign", "potted flower", "cupboard door", "pot holder", "pen holder", "key", "glass", "lid")
OTHER_PREDICATES = ("on", "has", "wearing", "of", "in", "near", "holding", "behind", "in front of", "with")

OBJECT_ALIAS_GROUPS = (
    "countertop,counter,counter top,kitchen counter,counters,countertops",
    "refrigerator,fridge,refrigerators,fridges",
    "television,tv,television set,televisions,tvs",
    "sofa,couch,couches,sofas",
    "table top,table,tables,dining table,coffee table",
    "garbage can,trash can,trash bin,garbage cans,trash cans",
    "houseplant,plant,potted plant,house plant,plants",
    "cell phone,phone,mobile phone,cellphone,phones",
    "remote control,remote,remotes,remote controls",
    "stove burner,stove,burner,stove top,burners,stoves",
    "stove knob,knob,knobs,stove knobs",
    "cabinet,cupboard,cupboards,cabinets",
    "coffee machine,coffee maker,coffeemaker,coffee makers",
    "dish sponge,sponge,sponges",
    "key chain,keys,keychain",
    "soap bar,soap,bar of soap",
    "towel holder,towel rack,towel bar",
    "paper towel roll,paper towels",
    "soap bottle,soap dispenser",
    "painting,paintings,framed picture",
    "microwave,microwave oven,microwaves",
    "tissue box,tissues",
    "toilet paper roll,roll of toilet paper",
    "wine bottle,bottle of wine,wine bottles",
    "alarm clock,clock,clocks",
    "lamp,table lamp,lamps,standing lamp",
    "sink basin,basin",
    "light switch,switch",
    "shelf,bookshelf,shelves",
    "bread,loaf of bread,breads",
    "bed,bedframe,beds",
    "cd,compact disc,cds",
)
PREDICATE_ALIAS_GROUPS = (
    "on,on top of,sitting on,is on,on a,resting on,sitting on top of",
    "near,next to,beside,by,next to a,close to",
    "in,inside,inside of,in a",
)


def _pluralise(name: str) -> str:
    if name.endswith(("s", "x", "ch", "sh")):
        return name + "es" if not name.endswith("s") else name
    if name.endswith("y") and name[-2:-1] not in "aeiou":
        return name[:-1] + "ies"
    return name + "s"


class SceneSampler:
    """Draws VG-style relationship records of indoor scenes (deterministic for a seed)."""

    def __init__(self, seed: int = 0, noise: float = 0.3, other_names: tuple[str, ...] = OTHER_NAMES):
        self.rng = random.Random(seed)
        self.noise = noise
        self.other = other_names
        self.rooms = list(ROOM_ITEMS)
        self.pairs = {room: [(i, r) for i, recs in items.items() for r in recs] for room, items in ROOM_ITEMS.items()}
        self.next_object = 1000
        self.next_rel = 1

    def name(self, t: str) -> str:
        rng = self.rng
        names = NAMES.get(t, (t.lower(),))
        # the first name is the most common, as in VG
        weights = [4] + [1] * (len(names) - 1)
        n = rng.choices(names, weights)[0]
        r = rng.random()
        if r < 0.06:
            n = _pluralise(n)
        elif r < 0.10:
            n = n.capitalize()
        elif r < 0.12:
            n = " " + n + " "
        return n

    def end(self, name: str, schema: str) -> dict:
        rng = self.rng
        self.next_object += 1
        box = {"h": rng.randint(10, 400), "w": rng.randint(10, 500), "y": rng.randint(0, 400),
               "x": rng.randint(0, 600)}
        key = name.strip().lower()
        if schema == "v1.0":
            return {"name": name, **box, "id": self.next_object}
        syn = SYNSETS.get(key) or (key.replace(" ", "_") + ".n.01")
        if schema == "v1.4" and rng.random() < 0.5:
            return {"names": [name], "object_id": self.next_object, "synsets": [syn], **box}
        return {"name": name, "object_id": self.next_object, "synsets": [syn], **box}

    def relationship(self, s: str, p: str, o: str, schema: str) -> dict:
        self.next_rel += 1
        rel: dict[str, Any] = {"predicate": p, "object": self.end(o, schema), "subject": self.end(s, schema)}
        if schema == "v1.0":
            rel["id"] = self.next_rel
        else:
            rel["relationship_id"] = self.next_rel
            rel["synsets"] = [p.strip().lower().split(" ")[0] + ".r.01"]
        return rel

    def image(self, image_id: int, schema: str = "v1.2", size: tuple[int, int] = (4, 14)) -> dict:
        rng = self.rng
        room = rng.choice(self.rooms)
        pairs = self.pairs[room]
        rels = []
        for _ in range(rng.randint(*size)):
            if rng.random() < self.noise:
                a = rng.choice(self.other)
                b = self.name(rng.choice(pairs)[1]) if rng.random() < 0.5 else rng.choice(self.other)
                if rng.random() < 0.5:
                    a, b = b, a
                rels.append(self.relationship(a, rng.choice(OTHER_PREDICATES), b, schema))
                continue
            item, rec = pairs[int(len(pairs) * rng.random() ** 1.3)]
            if rng.random() < 0.15:  # the receptacle as subject: "counter has toaster", "bed near window"
                rels.append(self.relationship(self.name(rec), rng.choice(NEAR_PREDICATES), self.name(item), schema))
            else:
                rels.append(self.relationship(self.name(item), rng.choice(ON_PREDICATES), self.name(rec), schema))
        key = "id" if schema == "v1.0" else "image_id"
        return {"relationships": rels, key: image_id}


def write_demo_corpus(folder: Path | str, seed: int = 0, images: int = 1600) -> list[Path]:
    """Write the demo relationships (gzip, reproducible bytes) and the demo alias files into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sampler = SceneSampler(seed)
    records = [sampler.image(i + 1, schema="v1.4" if i % 3 == 0 else "v1.2") for i in range(images)]
    raw = json.dumps(records, separators=(",", ":")).encode("utf-8")
    rel = folder / "demo_relationships.json.gz"
    buf = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0, compresslevel=9) as gz:
        gz.write(raw)
    rel.write_bytes(buf.getvalue())
    header = "# DEMO alias file written by kgtool (kgtool.graph.demo), not Visual Genome's; same format as VG's\n"
    oa = folder / "demo_object_alias.txt"
    pa = folder / "demo_relationship_alias.txt"
    # the header comment is kgtool's; VG's own files have no comments (both are read the same way)
    oa.write_text(header + "\n".join(OBJECT_ALIAS_GROUPS) + "\n", encoding="utf-8")
    pa.write_text(header + "\n".join(PREDICATE_ALIAS_GROUPS) + "\n", encoding="utf-8")
    return [rel, oa, pa]


if __name__ == "__main__":  # pragma: no cover - maintenance entry point
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "data" / "vg"
    for p in write_demo_corpus(target):
        print(p, p.stat().st_size)

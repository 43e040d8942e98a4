"""Room recipes of the built-in generator: what furniture and small objects each room type gets, and where
(``kgtool.scenes.generator`` drives them; ``kgtool.scenes.layout`` places things). One module per room type
(``recipe_kitchen``, ``recipe_living_room``, ``recipe_bedroom``, ``recipe_bathroom``); the pieces they share are
``kgtool.scenes.furniture``."""

from __future__ import annotations

from typing import Callable

from kgtool.scenes.layout import Layout
from kgtool.scenes.recipe_bathroom import bathroom
from kgtool.scenes.recipe_bedroom import bedroom
from kgtool.scenes.recipe_kitchen import kitchen
from kgtool.scenes.recipe_living_room import living_room

RECIPES: dict[str, Callable[[Layout], None]] = {
    "kitchen": kitchen, "living_room": living_room, "bedroom": bedroom, "bathroom": bathroom,
}

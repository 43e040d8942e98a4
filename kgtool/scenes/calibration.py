"""Per-floorplan size targets of the built-in generator: iTHOR's reachable cells.

``ITHOR_REACHABLE_CELLS[N]`` is the number of reachable agent positions (0.25 m grid) of iTHOR's FloorPlanN,
counted by kgtool in ALFRED's layouts (``FloorPlanN-layout.npy``, ai2thor 2.1.0; ALFRED is MIT-licensed). The
generator sizes built-in FloorPlanN to about that many reachable cells, so that each split of each room type
(the test kitchens 21-30 are iTHOR's smallest: mean 77 cells against 127 for kitchens 1-20) is as large as
iTHOR's, not only the room type as a whole. Only these counts are kept, not the layouts.
"""

from __future__ import annotations

ITHOR_REACHABLE_CELLS: dict[int, int] = {
    1: 129, 2: 115, 3: 104, 4: 69, 5: 99, 6: 134, 7: 268, 8: 172, 9: 76, 10: 203,
    11: 67, 12: 79, 13: 176, 14: 118, 15: 96, 16: 198, 17: 70, 18: 222, 19: 70, 20: 80,
    21: 105, 22: 136, 23: 96, 24: 61, 25: 27, 26: 76, 27: 43, 28: 101, 29: 65, 30: 59,
    201: 189, 202: 143, 203: 498, 204: 214, 205: 248, 206: 115, 207: 145, 208: 213, 209: 304, 210: 268,
    211: 125, 212: 104, 213: 292, 214: 186, 215: 377, 216: 150, 217: 153, 218: 420, 219: 213, 220: 237,
    221: 118, 222: 106, 223: 219, 224: 273, 225: 154, 226: 79, 227: 199, 228: 160, 229: 208, 230: 359,
    301: 87, 302: 45, 303: 81, 304: 109, 305: 85, 306: 93, 307: 89, 308: 98, 309: 362, 310: 67,
    311: 225, 312: 93, 313: 49, 314: 80, 315: 101, 316: 58, 317: 127, 318: 88, 319: 88, 320: 60,
    321: 82, 322: 98, 323: 189, 324: 93, 325: 186, 326: 101, 327: 77, 328: 62, 329: 88, 330: 136,
    401: 98, 402: 94, 403: 64, 404: 50, 405: 27, 406: 98, 407: 33, 408: 37, 409: 39, 410: 80,
    411: 67, 412: 49, 413: 69, 414: 50, 415: 57, 416: 70, 417: 58, 418: 48, 419: 31, 420: 28,
    421: 31, 422: 40, 423: 56, 424: 38, 425: 25, 426: 50, 427: 51, 428: 55, 429: 63, 430: 106,
}

"""ResNet-18 maps of a scrape's own frames: ``resnet18_featuremap.hdf5`` next to ``images.hdf5``.

The released visual checkpoints (SAVN, MJOLNIR-r) read ImageNet ResNet-18 ``layer4`` maps of AI2-THOR's
frames, which ``kgtool features build`` cannot give them (it encodes kgtool's own rendered frames). With
``scenes scrape --resnet-weights FILE`` every recorded floorplan's frames are encoded once, right after the
floorplan is recorded (so a resumed scrape never encodes a floorplan twice), into SAVN's layout: one float32
(512, 7, 7) dataset per state key. The SAVN importer passes the file through to the scene set, and the
trainer and the evaluator read it as they read a SAVN download's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.vision.savn_io import FEATURE_SHAPE, FEATURES_FILE, IMAGES_FILE, SavnWriter

BATCH = 32  # frames per encoder batch


def encode_floorplan(folder: Path, encoder: Any, input_size: int, states: int, keep_images: bool = True) -> int:
    """Encode ``folder/images.hdf5`` into ``folder/resnet18_featuremap.hdf5``; returns the maps written.

    ``states`` is the number of states recorded: every one needs its frame (a controller that returned none
    for some is named, with the first such count). Without ``keep_images`` the frames are removed afterwards.
    """
    import h5py  # lazy: h5py

    # the vision stage's encoder and SAVN writer, imported here to keep torch out of the scrape's import
    from kgtool.vision.features import encode_frames  # lazy: torch

    images = Path(folder) / IMAGES_FILE
    with h5py.File(images, "r") as f:
        keys = sorted(f.keys())
        if len(keys) != states:
            raise KgtoolError(f"{folder.name}: the controller returned frames for {len(keys)} of {states} states; "
                              f"--resnet-weights encodes every state's frame")
        attrs = {"kgtool": "resnet18_featuremap", "source": "scenes scrape", "input_size": input_size}
        with SavnWriter(Path(folder) / FEATURES_FILE, FEATURE_SHAPE, "float32", attrs=attrs) as out:
            for i in range(0, len(keys), BATCH):
                batch = keys[i:i + BATCH]
                frames = np.stack([np.asarray(f[k][()], dtype=np.uint8) for k in batch])
                out.write(batch, encode_frames(encoder, frames, input_size))
    if not keep_images:
        images.unlink()
    return len(keys)

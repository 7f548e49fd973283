"""Surfaces of the object families: colours, materials and printed faces, as one texture atlas per view.

The atlas has the 2 x 2 slots of :mod:`graspsr_lib.robot.part_meshes`: 0 the main material, 1 a second
one, 2 an accent (metal, rubber, a contrasting colour), 3 a printed face. Printed faces are procedural (a
background, colour bands, lines of random letters, a logo disc, sometimes a barcode) or, with probability
``photo_share``, a tinted crop of one of the super-resolution chapter's **training** photographs
(:data:`TRAINING_PHOTOGRAPHS`: the grey scikit-image photographs, which ``sr.experiments.load_sr_data`` only
ever puts on the training side; never an evaluation photograph, never a reference image).
"""
from __future__ import annotations

import string
from functools import lru_cache

import cv2
import numpy as np

from graspsr_lib.robot.objects import random_object_colour
from graspsr_lib.robot.scene import texture_pattern

TRAINING_PHOTOGRAPHS: tuple[str, ...] = ("brick", "camera", "coins", "grass", "gravel")
"""scikit-image photographs printed faces may show: the grey photographs of the embedded SR pool (training
side only; a test checks it against ``graspsr_lib.sr.embedded``)."""
ATLAS_PX = 512
SLOT_PX = ATLAS_PX // 2
_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_COMPLEX, cv2.FONT_HERSHEY_TRIPLEX,
          cv2.FONT_HERSHEY_PLAIN)


@lru_cache(maxsize=None)
def training_photograph(name: str) -> np.ndarray:
    """A grey training photograph of :data:`TRAINING_PHOTOGRAPHS`, float32 ``(H, W)`` in [0, 1]."""
    if name not in TRAINING_PHOTOGRAPHS:
        raise ValueError(f"training_photograph: {name!r}; expected one of {TRAINING_PHOTOGRAPHS}")
    from skimage import data

    image = getattr(data, name)()
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image.astype(np.float32) / 255.0


def _rgb255(colour) -> tuple[int, int, int]:
    return tuple(int(np.clip(round(255 * c), 0, 255)) for c in colour[:3])


def material_tile(rng: np.random.Generator, colour=None, size: int = SLOT_PX) -> np.ndarray:
    """uint8 ``(size, size, 3)``: a colour (default :func:`random_object_colour`) with a material pattern
    (blotchy plastic, wood grain, brushed noise) of contrast 0-30%."""
    colour = np.asarray(colour if colour is not None else random_object_colour(rng), dtype=np.float32)
    kind = str(rng.choice(("plain", "noise", "wood", "gravel")))
    pattern = texture_pattern(kind, rng, size)[..., None]
    image = colour * (1.0 + float(rng.uniform(0.0, 0.3)) * pattern)
    return np.clip(np.rint(image * 255), 0, 255).astype(np.uint8)


def printed_face(rng: np.random.Generator, size: int = SLOT_PX, *, photo_share: float = 0.25) -> np.ndarray:
    """uint8 ``(size, size, 3)`` packaging print: procedural, or (``photo_share``) a training photograph."""
    if rng.random() < photo_share:
        photo = training_photograph(str(rng.choice(TRAINING_PHOTOGRAPHS)))
        crop = int(rng.integers(size // 2, min(photo.shape)))
        y, x = int(rng.integers(0, photo.shape[0] - crop + 1)), int(rng.integers(0, photo.shape[1] - crop + 1))
        patch = cv2.resize(photo[y:y + crop, x:x + crop], (size, size), interpolation=cv2.INTER_AREA)[..., None]
        dark, light = np.asarray(random_object_colour(rng)) * 0.5, np.asarray(random_object_colour(rng)) * 0.5 + 0.5
        image = dark * (1 - patch) + light * patch
        return np.clip(np.rint(image * 255), 0, 255).astype(np.uint8)
    image = np.empty((size, size, 3), np.uint8)
    image[:] = _rgb255(random_object_colour(rng) if rng.random() < 0.6 else np.full(3, rng.uniform(0.85, 1.0)))
    for _ in range(int(rng.integers(1, 4))):
        y0 = int(rng.integers(0, size))
        height = int(rng.integers(size // 12, size // 3))
        cv2.rectangle(image, (0, y0), (size, y0 + height), _rgb255(random_object_colour(rng)), -1)
    if rng.random() < 0.6:
        centre = (int(rng.integers(size // 5, 4 * size // 5)), int(rng.integers(size // 5, 4 * size // 5)))
        cv2.circle(image, centre, int(rng.integers(size // 10, size // 4)), _rgb255(random_object_colour(rng)), -1)
    for _ in range(int(rng.integers(1, 5))):
        letters = "".join(rng.choice(list(string.ascii_uppercase + string.digits), int(rng.integers(3, 9))))
        scale = float(rng.uniform(0.6, 2.2))
        origin = (int(rng.integers(0, size // 3)), int(rng.integers(size // 8, size)))
        ink = (20, 20, 20) if rng.random() < 0.5 else _rgb255(random_object_colour(rng))
        cv2.putText(image, letters, origin, _FONTS[int(rng.integers(len(_FONTS)))], scale, ink,
                    int(rng.integers(1, 5)), cv2.LINE_AA)
    if rng.random() < 0.3:
        x0, y0 = int(rng.integers(0, size // 2)), int(rng.integers(size // 2, size - size // 6))
        for x in range(x0, x0 + size // 3, 3):
            if rng.random() < 0.5:
                cv2.line(image, (x, y0), (x, y0 + size // 8), (15, 15, 15), int(rng.integers(1, 3)))
    return image


def muted_colour(rng: np.random.Generator) -> np.ndarray:
    """:func:`random_object_colour` darkened by a factor 0.55-1 and moved 0-40% towards its grey: the real
    subset's objects are darker and less saturated than that palette (object value 0.50, saturation 0.34,
    :mod:`graspsr_lib.grasp.gap_statistics`)."""
    colour = np.asarray(random_object_colour(rng)) * rng.uniform(0.55, 1.0)
    return colour + rng.uniform(0.0, 0.4) * (colour.mean() - colour)


def object_atlas(rng: np.random.Generator) -> np.ndarray:
    """uint8 ``(ATLAS_PX, ATLAS_PX, 3)``: the four slots of one object view (main, second, accent, print).

    The accent is metal grey, black rubber or a colour; the second material is a second colour or, half
    the time, the main one again."""
    main = muted_colour(rng)
    second = main if rng.random() < 0.5 else muted_colour(rng)
    accent_kind = str(rng.choice(("metal", "black", "colour")))
    accent = {"metal": np.full(3, rng.uniform(0.5, 0.8)), "black": np.full(3, rng.uniform(0.05, 0.15)),
              "colour": np.asarray(random_object_colour(rng))}[accent_kind]
    tiles = [material_tile(rng, main), material_tile(rng, second), material_tile(rng, accent), printed_face(rng)]
    top = np.concatenate(tiles[:2], axis=1)
    bottom = np.concatenate(tiles[2:], axis=1)
    return np.ascontiguousarray(np.concatenate([top, bottom], axis=0))

"""Reading images and making the embedded model's input.

Any size or aspect is accepted: the image is centre-cropped to the head camera's 4:3
aspect (the larger dimension is trimmed evenly on both sides), then area-averaged
(PIL BOX filter) to MODEL_SIZE. The station's 640 x 480 image is only resized.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from common.errors import UserError

# (width, height) of the embedded model's input: the 640 x 480 head camera / 4.
MODEL_SIZE = (160, 120)
# The largest image accepted: 64 megapixels (8000 x 8000; a 48 MP phone photo fits), checked
# from the header before any pixel is decoded, so a decompression bomb (a small file that
# declares a huge image) is refused without allocating it. PIL's own limit is higher.
MAX_PIXELS = 64_000_000


def load_image(path: Path | str) -> np.ndarray:
    """RGB uint8 (H, W, 3) from a PNG/JPEG (or any format PIL reads); a missing,
    unreadable, corrupt, too small (< 8 x 8) or too large (> MAX_PIXELS, a decompression
    bomb) file raises a one-line UserError naming it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such image file")
    try:
        with warnings.catch_warnings():
            # PIL warns (DecompressionBombWarning) between its two limits; the size check
            # below decides instead.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                width, height = im.size
                if width * height > MAX_PIXELS:
                    raise UserError(f"{path}: image is {width} x {height} px, more than the "
                                    f"{MAX_PIXELS // 1_000_000} megapixels accepted")
                im.load()
                rgb = im.convert("RGB")
    except Image.DecompressionBombError as e:
        raise UserError(f"{path}: image too large ({' '.join(str(e).split())})") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, MemoryError) as e:
        raise UserError(f"{path}: not a readable image ({' '.join(str(e).split()) or type(e).__name__})") from None
    a = np.asarray(rgb, dtype=np.uint8)
    if a.shape[0] < 8 or a.shape[1] < 8:
        raise UserError(f"{path}: image is {a.shape[1]} x {a.shape[0]} px; at least 8 x 8 needed")
    return a


def crop_to_aspect(rgb: np.ndarray, aspect: float) -> np.ndarray:
    """Centre crop to width / height = aspect."""
    h, w = rgb.shape[:2]
    if abs(w / h - aspect) < 1e-3:
        return rgb
    if w / h > aspect:
        new_w = max(1, int(round(h * aspect)))
        x0 = (w - new_w) // 2
        return rgb[:, x0:x0 + new_w]
    new_h = max(1, int(round(w / aspect)))
    y0 = (h - new_h) // 2
    return rgb[y0:y0 + new_h]


def to_model_input(rgb: np.ndarray, size: tuple[int, int] = MODEL_SIZE) -> np.ndarray:
    """(height, width, 3) uint8 at `size` (width, height)."""
    rgb = crop_to_aspect(np.asarray(rgb)[:, :, :3], size[0] / size[1])
    if rgb.shape[1] == size[0] and rgb.shape[0] == size[1]:
        return np.ascontiguousarray(rgb, dtype=np.uint8)
    im = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8))
    return np.asarray(im.resize(size, Image.BOX), dtype=np.uint8)

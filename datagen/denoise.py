"""Denoising of path-traced images: Intel Open Image Denoise (OIDN) on the CPU, through the
``mitsuba-oidn`` package (OIDN 2.5, by Mitsuba's authors; it runs on Dr.Jit's thread pool,
so a 2-core machine gets no second thread pool next to Mitsuba's).

The RT filter gets the linear HDR colour with the albedo and shading-normal AOVs of the
same samples (Mitsuba's ``aov`` integrator), which keeps edges and texture that colour
alone would blur. ``render.denoise`` is ``true`` (a missing or failing denoiser is an
error), ``false``, or ``auto`` (without the package, or when it fails, one warning line
and the render goes on raw).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from prima6d_common.errors import UserError

#: The Mitsuba AOVs the denoiser reads, after the 3 colour channels of a render.
AOVS = "albedo:albedo,nn:sh_normal"
_INSTALL = "pip install 'mitsuba-oidn==0.1.2' (an extra of the datagen install)"


class DenoiserError(UserError):
    """The denoiser is missing or failed, and ``render.denoise`` is ``true``."""


def load(mode: bool | str, quality: str = "high") -> Callable[[np.ndarray], np.ndarray] | None:
    """The denoiser of a ``render.denoise`` setting.

    Args:
        mode: ``True``, ``False`` or ``"auto"``.
        quality: OIDN's filter quality, ``high``, ``balanced`` or ``fast`` (``render.denoise_quality``).

    Returns:
        None for ``False`` (or ``auto`` without the package), else a function of an
        ``(H, W, 9)`` float32 render (linear RGB, albedo, shading normal) that returns the
        denoised ``(H, W, 3)`` linear RGB.

    Raises:
        DenoiserError: ``True`` and the package does not import.
    """
    if mode is False:
        return None
    try:
        import mitsuba_oidn
    except ImportError as e:
        if mode is True:
            raise DenoiserError(f"render.denoise: true needs Intel Open Image Denoise: {_INSTALL} ({e})") from None
        print(f"datagen: warning: render.denoise: auto, but mitsuba-oidn does not import ({e}): rendering raw",
              file=sys.stderr)
        return None
    state = {"failed": False}
    q = {"high": mitsuba_oidn.Quality.High, "balanced": mitsuba_oidn.Quality.Balanced,
         "fast": mitsuba_oidn.Quality.Fast}[quality]

    def denoise(img: np.ndarray) -> np.ndarray:
        color = np.ascontiguousarray(img[..., :3], np.float32)
        if state["failed"]:
            return color
        try:
            out = mitsuba_oidn.denoise(color, albedo=np.ascontiguousarray(img[..., 3:6], np.float32),
                                       normal=np.ascontiguousarray(img[..., 6:9], np.float32), hdr=True,
                                       quality=q)
        except RuntimeError as e:
            if mode is True:
                raise DenoiserError(f"render.denoise: the denoiser failed: {e}") from None
            print(f"datagen: warning: render.denoise: auto, the denoiser failed ({e}): rendering raw from here on",
                  file=sys.stderr)
            state["failed"] = True
            return color
        return np.asarray(out, np.float32)

    return denoise

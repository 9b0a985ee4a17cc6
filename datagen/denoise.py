"""Denoising of path-traced images: Intel Open Image Denoise (OIDN) on the CPU, through the
``mitsuba-oidn`` package (OIDN 2.5, by Mitsuba's authors), on a private pool of
:data:`THREADS` threads.

The RT filter gets the linear HDR colour with albedo and shading-normal images, which keep
edges and texture that colour alone would blur. Those come from a separate pass of
Mitsuba's ``aov`` integrator at :data:`AUX_SPP` samples, given to OIDN as noise-free
(``clean_aux``): at 640 x 480 on 2 cores that pass takes 0.3 s, where nesting the path
tracer in the ``aov`` integrator (the AOVs of the same samples) doubled the render time,
and it denoised better (ldsampler 16 spp, 320 x 240: 41.0 dB against 40.1 dB nested).
``render.denoise`` is ``true`` (a missing or failing denoiser is an error), ``false``, or
``auto`` (without the package, or when it fails, one warning line and the render goes on
raw).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from prima6d_common.errors import UserError

#: The Mitsuba AOVs the denoiser reads: albedo (3 channels), then the shading normal (3).
AOVS = "albedo:albedo,nn:sh_normal"
#: Samples per pixel of the AOV pass: anti-aliased edges, no visible noise in albedo or normal.
AUX_SPP = 16
#: Threads of the denoiser's own pool. OIDN's output depends on its thread count (measured on
#: a datagen image: 1 and 2 threads agree to the bit, 3 and 4 differ by up to 5e-6), so a fixed
#: private pool keeps the bytes the same for any worker count or Mitsuba thread count.
THREADS = 2
_INSTALL = "pip install 'mitsuba-oidn==0.1.2' (an extra of the datagen install)"


class DenoiserError(UserError):
    """The denoiser is missing or failed, and ``render.denoise`` is ``true``."""


def load(mode: bool | str, quality: str = "high") -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
    """The denoiser of a ``render.denoise`` setting.

    Args:
        mode: ``True``, ``False`` or ``"auto"``.
        quality: OIDN's filter quality, ``high``, ``balanced`` or ``fast`` (``render.denoise_quality``).

    Returns:
        None for ``False`` (or ``auto`` without the package), else a function of the
        ``(H, W, 3)`` float32 linear RGB render and its ``(H, W, 6)`` AOVs (albedo, shading
        normal; :data:`AOVS`) that returns the denoised ``(H, W, 3)`` linear RGB.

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
    state: dict = {"failed": False, "device": None}
    q = {"high": mitsuba_oidn.Quality.High, "balanced": mitsuba_oidn.Quality.Balanced,
         "fast": mitsuba_oidn.Quality.Fast}[quality]

    def denoise(color: np.ndarray, aux: np.ndarray) -> np.ndarray:
        color = np.ascontiguousarray(color, np.float32)
        if state["failed"]:
            return color
        try:
            if state["device"] is None:
                dev = mitsuba_oidn.Device(mitsuba_oidn.DeviceType.CPU)
                dev.num_threads = THREADS
                dev.commit()
                state["device"] = dev
            out = mitsuba_oidn.denoise(color, albedo=np.ascontiguousarray(aux[..., 0:3], np.float32),
                                       normal=np.ascontiguousarray(aux[..., 3:6], np.float32), hdr=True,
                                       clean_aux=True, quality=q, device=state["device"])
        except RuntimeError as e:
            if mode is True:
                raise DenoiserError(f"render.denoise: the denoiser failed: {e}") from None
            print(f"datagen: warning: render.denoise: auto, the denoiser failed ({e}): rendering raw from here on",
                  file=sys.stderr)
            state["failed"] = True
            return color
        return np.asarray(out, np.float32)

    return denoise

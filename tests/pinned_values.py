"""Recorded values that pin behaviour exactly (see ``test_behaviour_pinned.py``): compare, or record
with ``FACECAP_RECORD_PINNED=1``."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

PINNED = Path(__file__).resolve().parent / "data" / "pinned.json"
RECORD = os.environ.get("FACECAP_RECORD_PINNED") == "1"
# Values must agree to this where the libraries and the CPU are those the values were recorded with
# (the same algorithms on the same inputs give identical floats; the margin only absorbs the CSV's
# 10 printed decimals) ...
ATOL = 2e-10
# ... and to this with other numpy/scipy/OpenCV releases or another CPU (the Blender version matrix: numpy 2.5,
# scipy 1.18 and OpenCV 5.1 round differently, up to 4e-7 in one solve; neutral calibration's two
# passes, the second on landmark offsets averaged by a mean shift over the rest frames, carry that
# to 3.4e-5 in the weights and 6.1e-5 in the batch's float32 keys; with the jaw line on fixed
# vertices 1.1e-4 in one of solve_default_prior's 360 values), still far below any change of
# behaviour (a changed default or algorithm moves these values by 1e-3 or more: the jaw default's
# change moved them by 0.06-0.24).
ATOL_OTHER_LIBRARIES = 5e-4
ENVIRONMENT_KEY = "_environment"


def environment() -> dict[str, str]:
    """What the numbers depend on: the library versions and the CPU, whose BLAS kernels (OpenBLAS
    picks them per CPU) sum in their own order — the same releases on an AMD EPYC and on the CPU
    the values were first recorded on differ by up to 1.6e-8 (solve_default_prior)."""
    import cv2
    import scipy

    return {"numpy": np.__version__, "scipy": scipy.__version__, "opencv": cv2.__version__, "cpu": cpu()}


def cpu() -> str:
    """The CPU's model name (Linux's ``/proc/cpuinfo``, else the platform's processor string) and
    the kernel set NumPy's OpenBLAS picked for it (``Haswell`` on this AMD EPYC, which has
    AVX-512: one model name can run different kernels)."""
    import platform

    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    core = _openblas_core()
    return f"{name} ({core})" if core else name


def _openblas_core() -> str | None:
    """The OpenBLAS kernel set NumPy's bundled OpenBLAS runs (None when it cannot be asked)."""
    import ctypes
    import glob

    here = Path(np.__file__).resolve().parent
    for lib in sorted(glob.glob(str(here.parent / "numpy.libs" / "*openblas*"))
                      + glob.glob(str(here.parent / "scipy_openblas*" / "lib" / "*openblas*"))):
        try:
            handle = ctypes.CDLL(lib)
        except OSError:
            continue
        for symbol in ("openblas_get_corename64_", "openblas_get_corename", "scipy_openblas_get_corename64_",
                       "scipy_openblas_get_corename"):
            fn = getattr(handle, symbol, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode(errors="replace")
    return None


def _load() -> dict:
    return json.loads(PINNED.read_text()) if PINNED.exists() else {}


def check_pinned(key: str, values, atol: float = ATOL) -> None:
    """Compare ``values`` with the recorded ones (or record them with FACECAP_RECORD_PINNED=1)."""
    values = np.asarray(values, dtype=np.float64)
    data = _load()
    if RECORD:
        data[ENVIRONMENT_KEY] = environment()
        data[key] = np.where(np.isnan(values), None, values).tolist()
        PINNED.parent.mkdir(parents=True, exist_ok=True)
        PINNED.write_text(json.dumps(data, indent=0, sort_keys=True))
        return
    assert key in data, f"no pinned values for {key!r}: record them (see the module docstring)"
    expected = np.array(data[key], dtype=np.float64)   # None → NaN
    assert expected.shape == values.shape
    if data.get(ENVIRONMENT_KEY, environment()) != environment():
        atol = max(atol, ATOL_OTHER_LIBRARIES)
    np.testing.assert_allclose(values, expected, rtol=0, atol=atol, equal_nan=True)



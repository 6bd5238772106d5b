"""Factory calibration of one lighthouse (base station), as the reprojection models consume it.

A base station sweeps two axes (LH1: axis 0 = the x sweep, axis 1 = the y sweep; LH2: axis 0 =
plane 0, axis 1 = plane 1).  Each axis carries seven factory-calibration terms, all radians or
dimensionless:

``phase``      constant angle offset (rad)
``tilt``       tilt of the sweep plane (see below for the form)
``curve``      curvature of the sweep plane
``gibphase``   phase of the "gib" (rotor wobble) term (rad)
``gibmag``     magnitude of the gib term (rad)
``ogeephase``  phase of the ogee term (rad; LH2 only, zero for LH1)
``ogeemag``    magnitude of the ogee term (LH2 only, zero for LH1)

**Tilt form.**  :class:`LighthouseCalibration` holds the value the reprojection model uses, which is
the value libsurvive keeps in ``BaseStationCal.tilt`` and writes to ``fcaltilt`` in its ``.json``:

* LH1: ``tilt = tan(tilt_angle)``, where ``tilt_angle`` is the half-float stored in the OOTX frame.
  (libsurvive applies ``tan`` when it reads a gen-1 OOTX frame.)
* LH2: ``tilt`` is the OOTX value itself, an angle in radians added to the +-30 deg plane slant.

Use :func:`calibration_from_dict` with ``tilt_form="ootx"`` for values straight from an OOTX
decoder (it applies the ``tan`` for LH1) and ``tilt_form="model"`` for values already in model form
(libsurvive ``.json`` files, survive-py station files).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

ArrayF = npt.NDArray[np.float64]

#: The seven per-axis terms, in libsurvive's ``BaseStationCal`` order.
CAL_FIELDS: tuple[str, ...] = ("phase", "tilt", "curve", "gibphase", "gibmag", "ogeephase", "ogeemag")

# Other spellings accepted by calibration_from_dict (libsurvive uses "gibpha", its .json "fcal*").
_ALIASES: dict[str, str] = {"gibpha": "gibphase", "gib_phase": "gibphase", "gib_mag": "gibmag",
                            "ogee_phase": "ogeephase", "ogee_mag": "ogeemag"}


def _axis_pair(v: Any, name: str) -> ArrayF:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"calibration field {name!r} needs 2 values (axis 0, axis 1), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"calibration field {name!r} is not finite: {a}")
    a = a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class LighthouseCalibration:
    """Per-axis factory calibration of one base station, in model form (see the module docstring).

    Every field is a read-only float array of shape (2,): index 0 = axis 0, index 1 = axis 1.
    """

    phase: ArrayF = field(default_factory=lambda: np.zeros(2))
    tilt: ArrayF = field(default_factory=lambda: np.zeros(2))
    curve: ArrayF = field(default_factory=lambda: np.zeros(2))
    gibphase: ArrayF = field(default_factory=lambda: np.zeros(2))
    gibmag: ArrayF = field(default_factory=lambda: np.zeros(2))
    ogeephase: ArrayF = field(default_factory=lambda: np.zeros(2))
    ogeemag: ArrayF = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        for name in CAL_FIELDS:
            object.__setattr__(self, name, _axis_pair(getattr(self, name), name))

    @staticmethod
    def zero() -> LighthouseCalibration:
        """The ideal station: every term zero."""
        return LighthouseCalibration()

    def is_zero(self) -> bool:
        return all(not np.any(getattr(self, n)) for n in CAL_FIELDS)

    def to_dict(self) -> dict[str, list[float]]:
        """Plain ``{"phase": [a0, a1], ...}`` in model form (round-trips through calibration_from_dict)."""
        return {n: [float(x) for x in getattr(self, n)] for n in CAL_FIELDS}

    def stacked(self) -> ArrayF:
        """(7, 2) array, rows in :data:`CAL_FIELDS` order, columns = axis."""
        return np.stack([getattr(self, n) for n in CAL_FIELDS])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LighthouseCalibration):
            return NotImplemented
        return bool(np.array_equal(self.stacked(), other.stacked()))

    def __hash__(self) -> int:
        return hash(self.stacked().tobytes())


def calibration_from_dict(
    d: Mapping[str, Any],
    *,
    generation: int,
    tilt_form: Literal["model", "ootx"] = "model",
) -> LighthouseCalibration:
    """Build a :class:`LighthouseCalibration` from a plain mapping of per-axis pairs.

    :param d: ``{"phase": [a0, a1], "tilt": [...], "curve": [...], "gibphase": [...],
        "gibmag": [...], "ogeephase": [...], "ogeemag": [...]}``.  Also accepted: libsurvive's
        spellings (``gibpha``) and ``.json`` keys with an ``fcal`` prefix (``fcalphase``...).
        Missing ``ogeephase``/``ogeemag`` default to zero (LH1 frames have none); any other missing
        field is an error.
    :param generation: 1 (LH1) or 2 (LH2); decides how ``tilt_form="ootx"`` is read.
    :param tilt_form: ``"model"`` if ``tilt`` is already what the model takes (LH1: tan(angle),
        LH2: angle); ``"ootx"`` if it is the raw OOTX value (LH1: an angle, converted with tan).
    :raises ValueError: on a missing field, a wrong shape, a non-finite value or a bad option.
    """
    if generation not in (1, 2):
        raise ValueError(f"generation must be 1 or 2, got {generation!r}")
    if tilt_form not in ("model", "ootx"):
        raise ValueError(f"tilt_form must be 'model' or 'ootx', got {tilt_form!r}")
    norm: dict[str, Any] = {}
    for key, value in d.items():
        k = str(key).lower()
        if k.startswith("fcal"):
            k = k[4:]
        k = _ALIASES.get(k, k)
        if k in CAL_FIELDS:
            norm[k] = value
    missing = [n for n in CAL_FIELDS if n not in norm and n not in ("ogeephase", "ogeemag")]
    if missing:
        raise ValueError(f"calibration dict lacks {missing}")
    values = {n: _axis_pair(norm.get(n, [0.0, 0.0]), n) for n in CAL_FIELDS}
    if tilt_form == "ootx" and generation == 1:
        values["tilt"] = np.tan(values["tilt"])
    return LighthouseCalibration(**values)

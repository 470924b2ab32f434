"""The finger as arrays: a planar serial chain of revolute joints driven by one tendon.

Implements the parameter side of docs/model.md §1–2 and the paper's Eq. 1 (flexure stiffness
K = E·I/d, I = w·t³/12) and the transmission of Eq. 13 in docs/model.md's linear reading
(X_j = r_j / r_1, actuator referred to the first pulley).

Pure numpy: build a :class:`FingerModel` from arrays (or from a pipeline's
``FingerConfig`` with :meth:`FingerModel.from_config`) and pass it to the functions of
:mod:`softcontact.model`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.errors import ModelError

if TYPE_CHECKING:  # pragma: no cover
    from softcontact.config import FingerConfig

__all__ = ["FingerModel", "flexure_bending_angle", "flexure_stiffness"]

FloatArray = NDArray[np.float64]


def flexure_stiffness(
    youngs_modulus_mpa: ArrayLike,
    width_mm: ArrayLike,
    thickness_mm: ArrayLike,
    length_mm: ArrayLike,
) -> FloatArray:
    """Pseudo-rigid-body stiffness of a rectangular flexure, K = E·I/d (Eq. 1), N·mm/rad.

    E in MPa (N/mm²), width w, thickness t and length d in mm; I = w·t³/12 (mm⁴).
    """
    E = np.asarray(youngs_modulus_mpa, dtype=float)
    w = np.asarray(width_mm, dtype=float)
    t = np.asarray(thickness_mm, dtype=float)
    d = np.asarray(length_mm, dtype=float)
    return E * (w * t**3 / 12.0) / d


def flexure_bending_angle(
    moment_nmm: ArrayLike,
    youngs_modulus_mpa: ArrayLike,
    width_mm: ArrayLike,
    thickness_mm: ArrayLike,
    length_mm: ArrayLike,
) -> FloatArray:
    """End rotation of the flexure as a cantilever under end moment M = T·h (Eq. 1), rad."""
    return np.asarray(moment_nmm, dtype=float) / flexure_stiffness(
        youngs_modulus_mpa, width_mm, thickness_mm, length_mm
    )


@dataclass(frozen=True, eq=False)
class FingerModel:
    """Arrays describing the chain, joint j (0-based here) followed by link j.

    Attributes
    ----------
    moment_arm_mm : (n,) tendon moment arm r_j of each joint.
    stiffness_nmm_per_rad : (n,) torsional stiffness k_j.
    preload_rad : (n,) pre-tightening angle θ_j0 (0 for flexures).
    link_length_mm : (n,) length L_j of the link after joint j.
    elastic : (n,) bool, True for an elastic joint with a stop (θ_j ≥ 0).
    phalanx : (n,) phalanx name of link j (``MCP``, ``PIP``, ``DIP``).
    names : (n,) joint names.
    half_thickness_mm : palmar surface offset from the link axis.
    """

    moment_arm_mm: FloatArray
    stiffness_nmm_per_rad: FloatArray
    preload_rad: FloatArray
    link_length_mm: FloatArray
    elastic: NDArray[np.bool_]
    phalanx: tuple[str, ...]
    names: tuple[str, ...] = field(default=())
    half_thickness_mm: float = 0.0

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("moment_arm_mm", "stiffness_nmm_per_rad", "preload_rad", "link_length_mm"):
            a = np.array(getattr(self, name), dtype=float, copy=True).reshape(-1)
            a.setflags(write=False)
            arrays[name] = a
        n = arrays["moment_arm_mm"].size
        elastic = np.array(self.elastic, dtype=bool, copy=True).reshape(-1)
        elastic.setflags(write=False)
        arrays["elastic"] = elastic
        for name, a in arrays.items():
            if a.size != n:
                raise ModelError(f"{name} has {a.size} entries, expected {n}")
        if n == 0:
            raise ModelError("a finger needs at least one joint")
        if np.any(arrays["moment_arm_mm"] <= 0) or np.any(arrays["stiffness_nmm_per_rad"] <= 0):
            raise ModelError("moment arms and stiffnesses must be > 0")
        if np.any(arrays["link_length_mm"] <= 0) or np.any(arrays["preload_rad"] < 0):
            raise ModelError("link lengths must be > 0 and preloads >= 0")
        if len(self.phalanx) != n:
            raise ModelError(f"phalanx has {len(self.phalanx)} entries, expected {n}")
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        names = tuple(self.names) or tuple(f"j{j + 1}" for j in range(n))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "phalanx", tuple(self.phalanx))

    @classmethod
    def from_config(cls, finger: FingerConfig) -> FingerModel:
        """Build the arrays from a validated pipeline ``[finger]`` section."""
        js = finger.joints
        return cls(
            moment_arm_mm=np.array([j.moment_arm_mm for j in js]),
            stiffness_nmm_per_rad=np.array([j.stiffness for j in js]),
            preload_rad=np.array([j.preload_rad for j in js]),
            link_length_mm=np.array([j.link_length_mm for j in js]),
            elastic=np.array([j.kind == "elastic" for j in js]),
            phalanx=tuple(j.phalanx for j in js),
            names=tuple(j.name for j in js),
            half_thickness_mm=finger.half_thickness_mm,
        )

    @property
    def n_joints(self) -> int:
        return int(self.moment_arm_mm.size)

    @property
    def transmission(self) -> FloatArray:
        """X_j = r_j / r_1: joint j receives X_j·T_a; θ_a = Σ X_j θ_j (docs/model.md §2)."""
        return self.moment_arm_mm / self.moment_arm_mm[0]

    @property
    def compliance(self) -> FloatArray:
        """C_j = 1 / k_j, rad/(N·mm)."""
        return 1.0 / self.stiffness_nmm_per_rad

    def links_of(self, phalanx: str) -> NDArray[np.int64]:
        """1-based link numbers on a phalanx."""
        return np.array([j + 1 for j, p in enumerate(self.phalanx) if p == phalanx], dtype=np.int64)

    def link_index(self, link: int) -> int:
        """0-based index of a 1-based link number, checked."""
        if not 1 <= int(link) <= self.n_joints:
            raise ModelError(f"link {link} out of range 1..{self.n_joints}")
        return int(link) - 1

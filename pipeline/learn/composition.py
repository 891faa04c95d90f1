"""The paper's ``b^3`` batch composition for supervised contrastive learning (MPSCL, Table 1).

Given ``b`` (image, cloud) pairs ``(I_i, P_i)``, ``b`` sampled rotations ``R_j`` and ``b`` sampled translations
``T_k`` (``0 <= i, j, k < b``), the composed batch holds every combination ``(I_i, P_i, R_j, T_k)`` -- image and
cloud always together -- so it has ``b^3`` samples. Composed sample ``n`` has

    ``n = i * b^2 + j * b + k``,   i.e. ``pair[n] = n // b^2``, ``rotation[n] = (n // b) % b``,
    ``translation[n] = n % b``,

which is the row order of Table 1: the image/cloud index varies slowest, then the rotation, and the translation
fastest (row 1 = ``(I_1, P_1, R_1, T_1)``, row 2 = ``(I_1, P_1, R_1, T_2)``, row ``b + 1`` = ``(I_1, P_1, R_2, T_1)``,
row ``b^2 + 1`` = ``(I_2, P_2, R_1, T_1)``, row ``b^3`` = ``(I_b, P_b, R_b, T_b)``; the table counts from 1, the
indices here from 0).

Labels (the table's "Labels" columns): the rotation label of a composed sample is its rotation index ``j`` and
its translation label its translation index ``k`` -- two samples share a label iff they were given the same
sampled rotation (resp. translation) parameters. The labels are only meaningful within one composed batch; the
``b`` rotations and translations are sampled afresh for every batch.

The perturbation of composed sample ``n`` is ``H_n = Trans(T_k) @ R_j`` applied to the camera-frame cloud of pair
``i`` (``p_mis = H_n @ p_cam``, see :mod:`pipeline.core.geometry`). Its "translation parameters" are the sampled
``T_k``; the regression target of the correction ``H_n^-1`` has translation ``-R_j^T T_k``, which depends on the
rotation too (this is what LCCNet's ``Trans @ R`` sampling implies; the paper does not say more).

An offsets pretraining phase has no rotation: its ``b`` rotations would all be the identity, so each of its ``b^3``
inputs would be there ``b`` times. ``compose(b, rotations=1)`` builds its ``b^2`` inputs instead (every pair with every
translation, ``n = i * b + k``, the rotation index always 0): the same distinct inputs at ``1/b`` of the cost. In
general ``compose(b, rotations=r)`` has ``b * r * b`` inputs, ``n = i * r * b + j * b + k``.

Groups (a calibpipe option, ``train.scl_groups``): ``compose(b, groups=g)`` stacks ``g`` such compositions in one
step, each with its own ``b`` pairs, ``r`` rotations and ``b`` translations, group ``q`` after group ``q - 1``:
``n = q * (b * r * b) + i * r * b + j * b + k`` with pair index ``q * b + i``, rotation index ``q * r + j`` and
translation index ``q * b + k``. The labels are these global indices, so two samples of different groups never share
a label (their parameters were drawn independently) and each group's samples are negatives of the others'. A step
of ``b = 2`` then holds ``2 g`` distinct pairs, rotations and translations instead of 2 (the learning review's
"2 independent targets per axis").

Only what does not depend on the perturbation can be shared between the ``r * b`` compositions of a pair: the RGB
image (so the RGB encoder runs ``b`` times, not ``b^3``, and :func:`expand_per_pair` replicates its output) and
the ground-truth cloud. The depth input depends on ``H_n`` and is made per composed sample.

Sampling (:func:`sample_rotations`, :func:`sample_translations`) matches
:func:`pipeline.core.geometry.sample_perturbation`: each angle and each offset uniform per axis in
``[-max, max)``, ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``; everything is torch (device and dtype as asked, a
``torch.Generator`` for reproducibility).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from pipeline.core.geometry import TRANSLATION_AXES, axis_mask

__all__ = [
    "Composition",
    "compose",
    "compose_perturbations",
    "expand_per_pair",
    "euler_xyz_to_matrix",
    "sample_rotations",
    "sample_translations",
]


@dataclass(frozen=True)
class Composition:
    """Index tensors of a composed batch, each ``(size,)`` int64, in Table 1's row order.

    ``pair[n]``: which of the ``b`` (image, cloud) pairs; ``rotation[n]``: which of the ``rotations`` rotations
    (``b`` in Table 1, 1 in an offsets pretraining phase); ``translation[n]``: which of the ``b`` translations;
    ``n = pair * rotations * b + rotation * b + translation`` within a group; ``groups`` such blocks one after the
    other, their indices global (see the module docstring)."""

    b: int
    rotations: int
    pair: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor
    groups: int = 1

    @property
    def size(self) -> int:
        """Number of composed samples, ``groups * b * rotations * b`` (``b^3`` in Table 1)."""
        return self.groups * self.b * self.rotations * self.b

    @property
    def pairs(self) -> int:
        """Distinct (image, cloud) pairs (and translations): ``groups * b``."""
        return self.groups * self.b

    @property
    def rotation_count(self) -> int:
        """Distinct rotations: ``groups * rotations``."""
        return self.groups * self.rotations

    @property
    def rotation_labels(self) -> torch.Tensor:
        """SCL labels of the rotation features: the rotation index (same label iff same sampled rotation)."""
        return self.rotation

    @property
    def translation_labels(self) -> torch.Tensor:
        """SCL labels of the translation features: the translation index (same label iff same translation)."""
        return self.translation


def _check_b(b: int, name: str = "b") -> int:
    if isinstance(b, bool) or not isinstance(b, int) or b < 1:
        raise ValueError(f"{name} must be a positive integer, got {b!r}")
    return b


def compose(b: int, device: torch.device | str | None = None, *, rotations: int | None = None,
            groups: int = 1) -> Composition:
    """The composition of ``b`` pairs, ``rotations`` rotations (default ``b``: Table 1's ``b^3``) and ``b``
    translations, ``groups`` times (see the module docstring for the order)."""
    _check_b(b)
    _check_b(groups, "groups")
    rotations = b if rotations is None else _check_b(rotations, "rotations")
    group, pair, rotation, translation = torch.meshgrid(  # last fastest
        *(torch.arange(n, dtype=torch.long, device=device) for n in (groups, b, rotations, b)), indexing="ij")
    return Composition(b=b, rotations=rotations, pair=(group * b + pair).reshape(-1),
                       rotation=(group * rotations + rotation).reshape(-1),
                       translation=(group * b + translation).reshape(-1), groups=groups)


def _check_composition(composition: Composition, b: int, name: str, rotations: bool = False) -> None:
    expected, what = (composition.rotation_count, "rotations") if rotations else (composition.pairs, "pairs")
    if expected != b:
        raise ValueError(f"{name} has {b} entries along dim 0 but the composition has {expected} {what}")


def compose_perturbations(
    rotations: torch.Tensor, translations: torch.Tensor, composition: Composition | None = None
) -> torch.Tensor:
    """Perturbations ``H (composition.size, 4, 4)`` of the composed batch: ``H_n = Trans(translations[k]) @
    rotations[j]`` with ``j = composition.rotation[n]``, ``k = composition.translation[n]``.

    ``rotations`` ``(groups * r, 3, 3)``, ``translations`` ``(groups * b, 3)`` metres (same dtype and device; the
    result has them). ``composition`` defaults to ``compose(b, rotations=r)`` (one group)."""
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
        raise ValueError(f"rotations must have shape (r, 3, 3), got {tuple(rotations.shape)}")
    if translations.ndim != 2 or translations.shape[1] != 3:
        raise ValueError(f"translations must have shape (b, 3), got {tuple(translations.shape)}")
    b, r = translations.shape[0], rotations.shape[0]
    if composition is None:
        composition = compose(b, device=rotations.device, rotations=r)
    _check_composition(composition, r, "rotations", rotations=True)
    _check_composition(composition, b, "translations")
    n = composition.size
    H = torch.zeros(n, 4, 4, dtype=rotations.dtype, device=rotations.device)
    H[:, :3, :3] = rotations.index_select(0, composition.rotation.to(rotations.device))
    H[:, :3, 3] = translations.to(rotations).index_select(0, composition.translation.to(rotations.device))
    H[:, 3, 3] = 1.0
    return H


def expand_per_pair(tensor: torch.Tensor, composition: Composition) -> torch.Tensor:
    """Replicate per-pair data ``(b, ...)`` to the composed batch ``(size, ...)``: row ``n`` is ``tensor[pair[n]]``.

    Use it for whatever does not depend on the perturbation, e.g. the RGB encoder's output (encode the ``b`` images
    once, reuse each for its ``rotations * b`` compositions). ``index_select`` along dim 0, so gradients flow back to
    the ``b`` originals."""
    if tensor.ndim < 1:
        raise ValueError("tensor must have a leading batch dimension")
    _check_composition(composition, tensor.shape[0], "tensor")
    return tensor.index_select(0, composition.pair.to(tensor.device))


def euler_xyz_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` for angles ``(..., 3) = (rx, ry, rz)`` radians -> ``(..., 3, 3)``.

    Torch twin of :func:`pipeline.core.geometry.euler_xyz_to_matrix` (same convention)."""
    if angles.ndim < 1 or angles.shape[-1] != 3:
        raise ValueError(f"angles must have shape (..., 3), got {tuple(angles.shape)}")
    cx, cy, cz = torch.cos(angles).unbind(-1)
    sx, sy, sz = torch.sin(angles).unbind(-1)
    # Rz @ Ry @ Rx written out.
    rows = [
        torch.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx], dim=-1),
        torch.stack([sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], dim=-1),
        torch.stack([-sy, cy * sx, cy * cx], dim=-1),
    ]
    return torch.stack(rows, dim=-2)


def _uniform(
    shape: tuple[int, ...],
    bound: float,
    generator: torch.Generator | None,
    dtype: torch.dtype | None,
    device: torch.device | str | None,
) -> torch.Tensor:
    if not bound >= 0:
        raise ValueError(f"the sampling range must be a non-negative number, got {bound}")
    if device is None and generator is not None:
        device = generator.device
    u = torch.rand(shape, generator=generator, dtype=dtype, device=device)
    return (2.0 * u - 1.0) * bound


def sample_rotations(
    b: int,
    max_rotation_rad: float,
    generator: torch.Generator | None = None,
    *,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """``b`` rotations ``(b, 3, 3)``: each of ``rx, ry, rz`` uniform in ``[-max, max)`` radians, ``R = Rz Ry Rx``.

    ``device`` defaults to the generator's device; ``dtype`` to torch's default dtype. The angles are recovered by
    :func:`pipeline.core.geometry.matrix_to_euler_xyz` (``max < pi/2``)."""
    _check_b(b)
    return euler_xyz_to_matrix(_uniform((b, 3), max_rotation_rad, generator, dtype, device))


def sample_translations(
    b: int,
    max_translation_m: float,
    generator: torch.Generator | None = None,
    *,
    axes: tuple[str, ...] = TRANSLATION_AXES,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """``b`` translations ``(b, 3)``: each of ``tx, ty, tz`` uniform in ``[-max, max)`` metres, and 0 on the camera
    axes not in ``axes`` (drawn all the same, so leaving an axis out does not change the others' values)."""
    _check_b(b)
    offsets = _uniform((b, 3), max_translation_m, generator, dtype, device)
    return offsets * torch.as_tensor(axis_mask(axes), dtype=offsets.dtype, device=offsets.device)

"""Fit a reconstruction and its pose to the depth, moving the code in the learned shape space.

The RGB-D encoder's code is one guess from a crop; the depth says where the visible
surface really is. The code, a small rotation (about the observed points' centroid) and a
translation are moved together by gradient descent so that the decoded cloud, posed in the
camera, passes through the observed points, while a prior keeps the code near the
encoder's. The decoder is the network's own, so every step stays a shape of the learned
space: a laptop's lid turns about its hinge, a bowl widens. ICP moves a fixed cloud; this
lets the shape give way where the cloud, not the pose, is wrong.

The fit term is a robust one-sided Chamfer distance, observed to reconstruction: the
reconstruction is complete and the view partial, so only the observed points must be
covered. Geman-McClure weighting ``d^2 / (d^2 + sigma^2)`` keeps mask pixels that leak
onto the table or a neighbour from pulling the shape. While fitting, only a fixed subset
of the decoder's template is decoded (its folds map each template point on its own, so
this is an exact subset of the cloud, at a fraction of the cost).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cass.geometry.rotations import axis_angle_to_matrix

__all__ = [
    "ShapeFit",
    "fit_shape",
    "FIT_STEPS",
    "FIT_LR_CODE",
    "FIT_LR_ROTATION",
    "FIT_LR_TRANSLATION",
    "FIT_SIGMA_M",
    "FIT_PRIOR",
    "FIT_TEMPLATE_POINTS",
]

# 20 steps of 128 points kept the gain of 40 of 256 on val at 0.43x the time (docs/results.md)
FIT_STEPS = 20  # Adam steps per object
FIT_LR_CODE = 0.05  # Adam's step on the code (the VAE's codes are about unit scale)
FIT_LR_ROTATION = 0.005  # radians per step: at most ~6 degrees in FIT_STEPS
FIT_LR_TRANSLATION = 0.002  # metres per step: at most 4 cm in FIT_STEPS
FIT_SIGMA_M = 0.03  # the Geman-McClure scale, metres
FIT_PRIOR = 0.1  # weight of mean((code - code0)^2) against the (unitless) fit term
FIT_TEMPLATE_POINTS = 128  # template points decoded per fit step


@dataclass
class ShapeFit:
    """The result of :func:`fit_shape`.

    Attributes:
        code: ``(N,)`` the fitted code.
        recon: ``(M, 3)`` its cloud in the object frame, ``s * decoder(code) - offset``
            (not centred on its box).
        R: ``(3, 3)``; t: ``(3,)`` the fitted pose (``R @ recon + t`` in the camera).
        before: the objective at the encoder's code and the given pose.
        after: the objective at the returned fit (the lowest seen; ``<= before``).
    """

    code: np.ndarray
    recon: np.ndarray
    R: np.ndarray
    t: np.ndarray
    before: float
    after: float


def _skew(w: torch.Tensor) -> torch.Tensor:
    """``(3,) -> (3, 3)``, the cross-product matrix of ``w``."""
    zero = w.new_zeros(())
    return torch.stack(
        [
            torch.stack([zero, -w[2], w[1]]),
            torch.stack([w[2], zero, -w[0]]),
            torch.stack([-w[1], w[0], zero]),
        ]
    )


def fit_shape(
    decoder: torch.nn.Module,
    code: np.ndarray,
    to_object: tuple[float, np.ndarray],
    R: np.ndarray,
    t: np.ndarray,
    observed: np.ndarray,
    steps: int = FIT_STEPS,
    pose: bool = True,
    sigma: float = FIT_SIGMA_M,
    prior: float = FIT_PRIOR,
    template_points: int = FIT_TEMPLATE_POINTS,
) -> ShapeFit:
    """Move ``code`` (and, with ``pose``, the pose) so the posed cloud covers ``observed``.

    A decoded cloud ``D`` ``(M, 3)`` sits in the camera at ``R @ (s * D - offset) + t``,
    with ``to_object = (s, offset (3,))`` (the scale ICP found and the shift that centred
    the network's cloud on its box).

    Args:
        decoder: a :class:`~cass.models.folding.FoldingDecoder` (or any module with a
            ``template`` ``(M, 3)`` and ``decoder(code, template)``); its weights are not
            changed (nor their ``requires_grad``).
        code: ``(N,)`` the encoder's code.
        to_object: ``(s, offset)`` as above.
        R: ``(3, 3)``; t: ``(3,)`` the object's pose.
        observed: ``(P, 3)`` the object's depth points, camera frame, metres, P >= 1.
        steps: Adam steps.
        pose: also fit a rotation about the observed centroid and a translation.
        sigma: the robust scale, metres. prior: the code prior's weight.
        template_points: how many template points are decoded per step (evenly spaced
            rows of the template; all of them if it has fewer).

    Returns:
        A :class:`ShapeFit`.
    """
    dev, dtype = decoder.template.device, decoder.template.dtype

    def tensor(x) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=dtype, device=dev)

    s = float(to_object[0])
    offset = tensor(to_object[1])
    R0, t0, obs = tensor(R), tensor(t), tensor(observed)
    code0 = tensor(code).reshape(1, -1)
    centre = obs.mean(dim=0)
    template = decoder.template
    pick = torch.linspace(0, len(template) - 1, min(template_points, len(template)))
    sub = template[pick.round().long().to(template.device)]

    z = code0.clone().requires_grad_(True)
    omega = torch.zeros(3, dtype=dtype, device=dev, requires_grad=True)
    delta = torch.zeros(3, dtype=dtype, device=dev, requires_grad=True)
    groups = [{"params": [z], "lr": FIT_LR_CODE}]
    if pose:
        groups += [
            {"params": [omega], "lr": FIT_LR_ROTATION},
            {"params": [delta], "lr": FIT_LR_TRANSLATION},
        ]
    opt = torch.optim.Adam(groups)

    def objective() -> torch.Tensor:
        Q = torch.linalg.matrix_exp(_skew(omega))  # the rotation about the centroid
        local = s * decoder(z, sub)[0] - offset  # (m, 3), object frame
        cloud = local @ (Q @ R0).T + Q @ (t0 - centre) + centre + delta  # camera frame
        d2 = torch.cdist(obs, cloud).pow(2).amin(dim=1)  # (P,)
        return (d2 / (d2 + sigma**2)).mean() + prior * (z - code0).pow(2).mean()

    requires = [p.requires_grad for p in decoder.parameters()]
    for p in decoder.parameters():
        p.requires_grad_(False)
    try:
        with torch.enable_grad():
            best = None
            for step in range(steps + 1):  # the start and each step's result
                opt.zero_grad()
                loss = objective()
                value = float(loss.detach())
                if best is None:
                    before = value
                if best is None or value < best[0]:
                    best = (
                        value,
                        z.detach().clone(),
                        omega.detach().clone(),
                        delta.detach().clone(),
                    )
                if step < steps:
                    loss.backward()
                    opt.step()
        after, z_best, omega_best, delta_best = best
        with torch.no_grad():
            recon = s * decoder(z_best)[0] - offset  # the whole template
    finally:
        for p, r in zip(decoder.parameters(), requires, strict=True):
            p.requires_grad_(r)

    def array(x: torch.Tensor) -> np.ndarray:
        return x.detach().cpu().numpy().astype(np.float64)

    # the fitted pose in float64 (exactly the given one without ``pose``)
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    if pose:
        Q = axis_angle_to_matrix(array(omega_best))
        c = array(centre)
        R, t = Q @ R, Q @ (t - c) + c + array(delta_best)
    return ShapeFit(array(z_best[0]), array(recon), R, t, before, after)

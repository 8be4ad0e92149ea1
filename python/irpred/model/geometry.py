"""Frame helpers in torch: angle wrapping, local frames, the relative descriptor r_ij.

Every feature the network sees is expressed relative to a pose (an agent's current pose or a
polyline's anchor pose), so a rigid motion of the whole scene leaves the features unchanged and the
outputs, decoded in each agent's frame, move with the scene.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "nearest_polylines", "local_to_frame", "polyline_anchors", "relative_descriptor", "rotate", "to_local",
    "wrap_angle",
]


def wrap_angle(angle: Tensor) -> Tensor:
    """Wrap angles to [-pi, pi) (the scene format's convention)."""
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def rotate(xy: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate vectors (..., 2) counter-clockwise by the angle whose cos/sin broadcast against (...)."""
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack((cos * x - sin * y, sin * x + cos * y), dim=-1)


def to_local(xy: Tensor, pose: Tensor) -> Tensor:
    """Points (..., 2) in the frame of ``pose`` (..., 3) = (x, y, yaw), broadcast over the middle axes."""
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    return rotate(xy - pose[..., :2], c, -s)


def local_to_frame(xy: Tensor, pose: Tensor) -> Tensor:
    """The inverse of :func:`to_local`: points given in ``pose``'s frame, back in the shared frame."""
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    return rotate(xy, c, s) + pose[..., :2]


def polyline_anchors(points: Tensor, mask: Tensor) -> Tensor:
    """Anchor pose (..., 3) of each polyline (..., S, 3): the centroid of its valid points and the
    circular mean of their yaws. Both follow a rigid motion of the scene exactly. Empty polylines get
    the zero pose (they are masked everywhere)."""
    w = mask.to(points.dtype)
    count = w.sum(-1).clamp_min(1.0)
    centre = (points[..., :2] * w[..., None]).sum(-2) / count[..., None]
    yaw = torch.atan2((torch.sin(points[..., 2]) * w).sum(-1), (torch.cos(points[..., 2]) * w).sum(-1))
    return torch.cat((centre, yaw[..., None]), dim=-1)


def relative_descriptor(query_pose: Tensor, key_pose: Tensor, distance_scale: float) -> Tensor:
    """r_ij = [sin a, cos a, sin b, cos b, |d| / distance_scale] for every (query i, key j) pair.

    ``query_pose`` (B, Q, 3), ``key_pose`` (B, K, 3) shared by all queries or (B, Q, K, 3) per query
    -> (B, Q, K, 5). ``a`` is the heading difference theta_j - theta_i, ``b`` the bearing of key j seen
    from query i's heading, ``d`` their distance.
    """
    if key_pose.dim() == 3:
        key_pose = key_pose[:, None]
    delta = key_pose[..., :2] - query_pose[:, :, None, :2]  # (B, Q, K, 2)
    qc = torch.cos(query_pose[..., 2])[:, :, None]
    qs = torch.sin(query_pose[..., 2])[:, :, None]
    along = qc * delta[..., 0] + qs * delta[..., 1]
    across = qc * delta[..., 1] - qs * delta[..., 0]
    dist2 = along * along + across * across
    # coincident points (self-pairs): bearing 0, whatever the signs of the zeros (atan2(0, -0) = pi)
    same = dist2 < 1e-12
    b = torch.atan2(torch.where(same, torch.zeros_like(across), across),
                    torch.where(same, torch.ones_like(along), along))
    a = key_pose[..., 2] - query_pose[:, :, None, 2]
    dist = torch.sqrt(dist2 + 1e-12) / distance_scale
    return torch.stack((torch.sin(a), torch.cos(a), torch.sin(b), torch.cos(b), dist), dim=-1)


def nearest_polylines(agent_xy: Tensor, points: Tensor, point_mask: Tensor, count: int) -> tuple[Tensor, Tensor]:
    """The ``count`` polylines closest to each agent (by the distance to their nearest valid point).

    ``agent_xy`` (B, N, 2), ``points`` (B, P, S, >=2), ``point_mask`` (B, P, S) -> indices (B, N, C)
    into P and a validity mask (B, N, C) (False where fewer than C polylines exist). Distances are
    frame-invariant, so the selection follows a rigid motion of the scene.

    Polylines at exactly the same distance are common (chunks of one lane share their end point, lanes
    leaving one node share their first), and ``torch.topk`` picked among such ties by its own internal
    order, which changed with the map's order, its padding, the device, or a rigid motion of the scene
    (a 3 m move of a predicted mean on highway-env scenes). Ties are broken by the distance to the
    polylines' centroid of valid points (also frame-invariant), then by the index (stable sorts).
    """
    diff = points[:, None, :, :, :2] - agent_xy[:, :, None, None, :]  # (B, N, P, S, 2)
    d2 = (diff * diff).sum(-1).masked_fill(~point_mask[:, None], float("inf")).amin(-1)  # (B, N, P)
    w = point_mask.to(points.dtype)
    centre = (points[..., :2] * w[..., None]).sum(-2) / w.sum(-1).clamp_min(1.0)[..., None]  # (B, P, 2)
    dc = centre[:, None] - agent_xy[:, :, None, :]  # (B, N, P, 2)
    c2 = (dc * dc).sum(-1).masked_fill(~point_mask.any(-1)[:, None], float("inf"))
    c = min(count, d2.shape[-1])
    by_centre = torch.sort(c2, dim=-1, stable=True).indices
    order = torch.sort(torch.gather(d2, -1, by_centre), dim=-1, stable=True).indices
    idx = torch.gather(by_centre, -1, order[..., :c])
    return idx, torch.isfinite(torch.gather(d2, -1, idx))

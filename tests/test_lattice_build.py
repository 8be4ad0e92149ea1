"""The Rust lattice build (``_riskcore.frenet_build`` behind ``irpred.planning.lattice``) and the Rust
projection onto the route (``_riskcore.frenet_project`` behind ``ReferencePath.project``) against the
NumPy code they replaced, kept here as the oracles: the same operations in the same order, so the
builds agree to the last bits of ``atan2``, ``hypot`` and ``pow`` (whose vectorised NumPy versions may
round differently from libm) and the projections bit for bit, and bad input raises a ``ValueError``
naming the argument."""

from __future__ import annotations

import numpy as np
import pytest

from irpred import _riskcore
from irpred.planning import EgoState, LatticeConfig, PlanningError, ReferencePath, planning_candidates
from irpred.planning.lattice import _build

FloatArray = np.ndarray


# ------------------------------------------------------------------ the NumPy oracle (session-13 code)


def _lerp(ref: ReferencePath, s: FloatArray) -> list[FloatArray]:
    s = np.clip(s, ref.s[0], ref.s[-1])
    i = np.clip(np.searchsorted(ref.s, s, side="right") - 1, 0, len(ref.s) - 2)
    w = (s - ref.s[i]) / (ref.s[i + 1] - ref.s[i])
    out = []
    for table in (ref.xy[:, 0], ref.xy[:, 1], ref.heading, ref.curvature):
        lo = table[i]
        out.append(lo + w * (table[i + 1] - lo))
    return out


def _numpy_project(ref: ReferencePath, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """ReferencePath.project before session 22: the nearest vertex through one points x vertices
    table (|p|^2 - 2 p.v + |v|^2), then the foot point on its two adjacent segments."""
    flat = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    near = np.argmin((ref.xy**2).sum(axis=1)[None, :] - 2.0 * (flat @ ref.xy.T), axis=1)
    segs = np.stack([np.clip(near - 1, 0, len(ref.xy) - 2), np.clip(near, 0, len(ref.xy) - 2)], axis=1)
    a, b = ref.xy[segs], ref.xy[segs + 1]
    ab = b - a
    ab2 = np.maximum((ab**2).sum(-1), 1e-12)
    u = np.clip(((flat[:, None] - a) * ab).sum(-1) / ab2, 0.0, 1.0)
    foot = a + u[..., None] * ab
    dist2 = ((flat[:, None] - foot) ** 2).sum(-1)
    pick = np.argmin(dist2, axis=1)
    idx = np.arange(len(flat))
    k, uk = segs[idx, pick], u[idx, pick]
    s = ref.s[k] + uk * (ref.s[k + 1] - ref.s[k])
    rel, seg = flat - foot[idx, pick], ab[idx, pick]
    cross = seg[:, 0] * rel[:, 1] - seg[:, 1] * rel[:, 0]
    return s, np.sign(cross) * np.sqrt(dist2[idx, pick])


def _longitudinal(v0: float, a0: float, v_end: FloatArray, duration: FloatArray, times: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
    T = duration[:, None]
    t = np.minimum(times[None, :], T)
    delta = v_end[:, None] - v0 - a0 * T
    c4 = -(delta + a0 * T / 2.0) / (2.0 * T**3)
    c3 = (-a0 - 12.0 * c4 * T**2) / (6.0 * T)
    speed = v0 + t * (a0 + t * (3 * c3 + t * (4 * c4)))
    jerk = 6 * c3 + 24 * c4 * t
    jerk[(times[None, :] > T) | (speed <= 0.0)] = 0.0
    return np.maximum(speed, 0.0, out=speed), jerk


def _floor_wrap(yaw: FloatArray) -> FloatArray:
    """The build's yaw wrap before session 39 (one floor): outside [-pi, pi) at the double below pi."""
    return yaw - (2.0 * np.pi) * np.floor((yaw + np.pi) * (0.5 / np.pi))


def _wrap_yaw(yaw: FloatArray) -> FloatArray:
    """Into [-pi, pi), as ``frenet::wrap_yaw``: the floor wrap where it lands inside, else fmod's exact
    remainder shifted once."""
    w = _floor_wrap(np.asarray(yaw, dtype=np.float64))
    out = ~((w >= -np.pi) & (w < np.pi))
    if out.any():
        r = np.fmod(np.asarray(yaw, dtype=np.float64)[out], 2.0 * np.pi)
        w = np.array(w, copy=True)
        w[out] = np.where(r >= np.pi, r - 2.0 * np.pi, np.where(r < -np.pi, r + 2.0 * np.pi, r))
    return w


def _numpy_build(reference: ReferencePath, ego: EgoState, v_end: FloatArray, d_end: FloatArray,
                 duration: FloatArray, config: LatticeConfig) -> tuple[FloatArray, FloatArray]:
    T, dt = config.horizon_steps, config.dt
    s0, d0 = reference.project(np.array([ego.x, ego.y]))
    _, h0, k0 = reference.frame_at(s0)
    heading_err = float(np.arctan2(np.sin(ego.yaw - h0), np.cos(ego.yaw - h0)))
    along0 = max(0.2, 1.0 - float(k0) * float(d0))
    sdot0 = max(ego.speed, 0.0) * np.cos(heading_err) / along0
    sub = 4
    fine = (np.arange(T * sub) + 1.0) * dt / sub
    speed_f, jerk_f = _longitudinal(sdot0, ego.acceleration, v_end, duration, fine)
    v_prev = np.concatenate([np.full((len(v_end), 1), max(sdot0, 0.0)), speed_f[:, :-1]], axis=1)
    ds = np.cumsum(0.5 * (speed_f + v_prev) * (dt / sub), axis=1)[:, sub - 1::sub]
    px, py, h, k = _lerp(reference, s0 + ds)
    sdot = speed_f[:, sub - 1::sub]
    max_jerk = np.abs(jerk_f).max(axis=1)
    slope0_s = np.tan(np.clip(heading_err, -1.2, 1.2)) * along0
    blend = max(config.lateral_distance_min, ego.speed * config.lateral_time)
    a1 = np.float64(slope0_s * blend)
    u = ds / blend
    uc = np.clip(u, 0.0, 1.0)
    u2 = uc * uc
    u3 = u2 * uc
    shape = u3 * (10.0 + uc * (-15.0 + uc * 6.0))
    dshape = u2 * (30.0 + uc * (-60.0 + uc * 30.0))
    base = d0 + a1 * (uc + u3 * (4.0 + uc * (-7.0 + uc * 3.0)))
    dbase = a1 * (1.0 + u2 * (12.0 + uc * (-28.0 + uc * 15.0)))
    r0 = (d_end - d0 - a1)[:, None]
    d = np.where(u >= 1.0, d_end[:, None], shape * r0 + base)
    dd_ds = np.where(u >= 1.0, 0.0, dshape * r0 + dbase) * (1.0 / blend)
    along = 1.0 - k * d
    yaw = h + np.arctan2(dd_ds, along)
    states = np.empty((len(v_end), T, 4))
    states[..., 0] = px - d * np.sin(h)
    states[..., 1] = py + d * np.cos(h)
    states[..., 2] = _wrap_yaw(yaw)
    states[..., 3] = sdot * np.hypot(along, dd_ds)
    return states, max_jerk


# ------------------------------------------------------------------------------------------- tests


def _routes() -> list[np.ndarray]:
    line = np.stack([np.linspace(0.0, 120.0, 50), np.zeros(50)], axis=1)
    a = np.linspace(0.0, np.pi / 2, 60)  # a left quarter turn of radius 15 m after 20 m straight
    turn = np.concatenate([np.stack([np.linspace(-20.0, 0.0, 20), np.full(20, -15.0)], axis=1),
                           np.stack([15.0 * np.sin(a), -15.0 * np.cos(a)], axis=1)])
    s = np.linspace(0.0, 80.0, 200)
    wave = np.stack([s, 3.0 * np.sin(s / 10.0)], axis=1)
    return [line, turn, wave]


@pytest.mark.parametrize("route", range(3))
def test_rust_build_is_the_numpy_build(route: int) -> None:
    ref = ReferencePath(_routes()[route])
    rng = np.random.default_rng(route)
    worst = {"xy": 0.0, "yaw": 0.0, "speed": 0.0}
    for preset in ("small", "default", "large"):
        cfg = LatticeConfig.preset(preset)
        for _ in range(4):
            s = rng.uniform(0.0, 0.5 * ref.length)
            (p,), h, _ = ref.frame_at(np.array([s]))
            d = rng.uniform(-1.5, 1.5)
            ego = EgoState(float(p[0] - d * np.sin(h[0])), float(p[1] + d * np.cos(h[0])),
                           float(h[0] + rng.uniform(-0.6, 0.6)), float(rng.uniform(0.0, 12.0)),
                           float(rng.uniform(-4.0, 3.0)))
            n = cfg.size
            v = rng.choice(np.linspace(cfg.min_speed, cfg.max_speed, cfg.n_speeds), n)
            dd = rng.uniform(-cfg.max_offset, cfg.max_offset, n)
            tt = rng.choice(np.asarray(cfg.durations), n)
            got, got_jerk = _build(ref, ego, v, dd, tt, cfg)
            want, want_jerk = _numpy_build(ref, ego, v, dd, tt, cfg)
            assert got.shape == want.shape == (n, cfg.horizon_steps, 4)
            np.testing.assert_allclose(got_jerk, want_jerk, rtol=1e-13, atol=1e-12)
            worst["xy"] = max(worst["xy"], float(np.abs(got[..., :2] - want[..., :2]).max()))
            dyaw = np.abs(np.angle(np.exp(1j * (got[..., 2] - want[..., 2]))))
            worst["yaw"] = max(worst["yaw"], float(dyaw.max()))
            worst["speed"] = max(worst["speed"], float(np.abs(got[..., 3] - want[..., 3]).max()))
            assert np.all(got[..., 2] >= -np.pi) and np.all(got[..., 2] < np.pi)
    # a few ulps of metres and radians: the rounding of atan2 / hypot / pow, nothing else
    assert worst["xy"] < 1e-12 and worst["yaw"] < 1e-13 and worst["speed"] < 1e-12, worst


@pytest.mark.parametrize("route", range(3))
def test_rust_projection_is_the_numpy_projection(route: int) -> None:
    ref = ReferencePath(_routes()[route])
    rng = np.random.default_rng(10 + route)
    # scattered points (the candidates' ends, other cars) and lines walked along (road edges)
    scattered = ref.xy[rng.integers(0, len(ref.xy), 2000)] + rng.normal(0.0, 5.0, (2000, 2))
    s_line = np.linspace(-5.0, ref.length + 20.0, 600)
    line = ref.to_cartesian(s_line, np.full_like(s_line, 3.5))
    for pts in (scattered, line, ref.xy[::7]):
        got_s, got_d = ref.project(pts)
        want_s, want_d = _numpy_project(ref, pts)
        np.testing.assert_array_equal(got_s, want_s)
        np.testing.assert_array_equal(got_d, want_d)
    # shapes: one point, a (..., 2) stack, none
    s1, d1 = ref.project(scattered[0])
    assert s1.shape == d1.shape == ()
    assert (float(s1), float(d1)) == tuple(float(v[0]) for v in _numpy_project(ref, scattered[:1]))
    s3, d3 = ref.project(scattered[:12].reshape(3, 4, 2))
    assert s3.shape == d3.shape == (3, 4)
    np.testing.assert_array_equal(s3.reshape(-1), ref.project(scattered[:12])[0])
    s0, d0 = ref.project(np.zeros((0, 2)))
    assert s0.shape == d0.shape == (0,)


def test_projection_rejects_bad_points_naming_the_argument() -> None:
    ref = ReferencePath(_routes()[0])
    with pytest.raises(PlanningError, match="xy: points must be finite"):
        ref.project(np.array([[1.0, np.nan]]))
    with pytest.raises(PlanningError, match=r"xy: expected points of shape \(\.\.\., 2\)"):
        ref.project(np.zeros((4, 3)))
    s = np.arange(10.0)
    with pytest.raises(ValueError, match=r"points: expected shape \(P, 2\), got \(2, 3\)"):
        _riskcore.frenet_project(s, s, s, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="reference.s: must be strictly increasing"):
        _riskcore.frenet_project(s[::-1].copy(), s, s, np.zeros((1, 2)))
    with pytest.raises(ValueError, match="reference.y: must have the length of reference.s"):
        _riskcore.frenet_project(s, s, s[:5].copy(), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="points: must be a C-contiguous"):
        _riskcore.frenet_project(s, s, s, np.zeros((4, 4))[:, ::2])


def test_frenet_project_refuses_fortran_ordered_points() -> None:
    """Regression: the binding took any contiguous buffer, so a Fortran-ordered (P, 2) array was read
    as x0, x1, ..., y0, y1, ... and projected the wrong points without an error."""
    s = np.arange(10.0)
    points = np.array([[1.0, 0.5], [3.0, -0.5], [5.0, 1.0]])
    along, lateral = _riskcore.frenet_project(s, s, np.zeros(10), points)
    assert np.array_equal(along, [1.0, 3.0, 5.0]) and np.array_equal(lateral, [0.5, -0.5, 1.0])
    with pytest.raises(ValueError, match="points: must be a C-contiguous float64 array"):
        _riskcore.frenet_project(s, s, np.zeros(10), np.asfortranarray(points))
    ref = ReferencePath(np.stack([s, np.zeros(10)], axis=1))  # the Python API makes its own copy
    assert np.allclose(ref.project(np.asfortranarray(points))[1], [0.5, -0.5, 1.0])


def test_planning_candidates_keep_their_contract_through_rust() -> None:
    ref = ReferencePath(_routes()[1])
    ego = EgoState(-18.0, -15.0, 0.0, 8.0)
    cand = planning_candidates(ref, ego, LatticeConfig.preset("small"))
    assert cand.states.dtype == np.float64 and cand.states.flags.c_contiguous
    assert len(cand) == len(cand.end_speed) == len(cand.family) > 0
    assert np.all(np.isfinite(cand.states))


def test_frenet_build_rejects_bad_input_naming_the_argument() -> None:
    s = np.arange(10.0)
    z = np.zeros(10)
    ok = dict(s0=0.0, d0=0.0, speed=1.0, acceleration=0.0, slope=0.0, blend=5.0, steps=10, dt=0.1)
    one = np.ones(1)
    with pytest.raises(ValueError, match="end_offset: must have the length of end_speed"):
        _riskcore.frenet_build(s, s, z, z, z, one, np.zeros(2), one, **ok)
    with pytest.raises(ValueError, match="reference.s: must be strictly increasing"):
        _riskcore.frenet_build(s[::-1].copy(), s, z, z, z, one, one, one, **ok)
    with pytest.raises(ValueError, match="duration: must be > 0"):
        _riskcore.frenet_build(s, s, z, z, z, one, one, np.zeros(1), **ok)
    with pytest.raises(ValueError, match="blend: must be a positive"):
        _riskcore.frenet_build(s, s, z, z, z, one, one, one, **{**ok, "blend": 0.0})
    with pytest.raises(ValueError, match="x: must be a C-contiguous"):
        _riskcore.frenet_build(s, np.arange(20.0)[::2], z, z, z, one, one, one, **ok)


def test_session_38_a_profile_that_is_not_finite_is_an_error_not_a_standing_candidate() -> None:
    """Regression (session 38): a duration of 1e-110 s overflowed the Rust build's quartic to NaN,
    which its ``max(0.0)`` made a candidate standing still with max |jerk| 0 (the NumPy build gave NaN):
    ``LatticeConfig(durations=(1e-110, 1.0))`` planned 50 standing candidates labelled with end speeds
    up to 12 m/s. A subnormal blend (``lateral_distance_min=1e-320``, AV standing) gave NaN states."""
    ref = ReferencePath(_routes()[0])
    with pytest.raises(ValueError, match=r"duration: element \d+ \(1e-110 s"):
        planning_candidates(ref, EgoState(0.0, 0.0, 0.0, 5.0), LatticeConfig.preset("small", durations=(1e-110, 1.0)))
    with pytest.raises(ValueError, match="blend: must be a positive finite distance of at least"):
        planning_candidates(ref, EgoState(0.0, 0.0, 0.0, 0.0),
                            LatticeConfig.preset("small", lateral_distance_min=1e-320))
    s, z, one = np.arange(10.0), np.zeros(10), np.ones(1)
    ok = dict(s0=0.0, d0=0.0, speed=1.0, acceleration=0.0, slope=0.0, blend=5.0, steps=10, dt=0.1)
    with pytest.raises(ValueError, match=r"substeps: must lie in 1\.\.=1024"):
        _riskcore.frenet_build(s, s, z, z, z, one, one, one, **ok, substeps=10**12)
    # the planner's own durations and a standing AV still build
    cand = planning_candidates(ref, EgoState(0.0, 0.0, 0.0, 0.0), LatticeConfig.preset("small"))
    assert len(cand) > 0 and np.all(np.isfinite(cand.states))


def test_session_38_a_closed_route_is_refused_not_left_along_its_extension() -> None:
    """Regression (session 38): a closed loop was extended straight from its end, along the loop's
    start, so an AV just past the start was projected beyond the end and every candidate drove off the
    loop (end points 22-65 m from a 20 m loop's centre). Closed polylines are refused; the part of the
    loop ahead of the AV (three quarters of a lap) projects the AV onto its start."""
    import numpy as np
    import pytest

    from irpred.planning.lattice import PlanningError, ReferencePath

    angles = np.linspace(0.0, 2 * np.pi, 200)
    loop = 20.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    loop[-1] = loop[0]  # exactly closed, as a user appending the first point builds it
    with pytest.raises(PlanningError, match="closed polyline"):
        ReferencePath(loop)
    ahead = ReferencePath(loop[:150])  # three quarters of the lap, from the start on
    s, d = ahead.project(np.array([20.2 * np.cos(0.15), 20.2 * np.sin(0.15)]))  # 3 m on, 0.2 m outside
    assert float(s) == pytest.approx(3.0, abs=0.05) and float(d) == pytest.approx(-0.2, abs=0.01)


def test_session_39_a_yaw_just_below_pi_stays_in_the_half_open_range() -> None:
    """Session 39: the build's arithmetic wrap (and this file's oracle) mapped the yaw just below pi to
    -(pi + 1 ulp), outside the documented [-pi, pi); a reference heading there gave such states. The
    new wrap equals the old one bit for bit wherever the old one landed inside the range."""
    below_pi = np.nextafter(np.pi, 0.0)
    rng = np.random.default_rng(39)
    edges = (2 * np.arange(-50, 51) + 1) * np.pi
    assert _floor_wrap(np.array([below_pi]))[0] < -np.pi  # the old defect
    s = np.arange(40) * 0.5
    z = np.zeros(40)
    states, _ = _riskcore.frenet_build(s, -s, z, np.full(40, below_pi), z, np.array([5.0]), np.array([0.0]),
                                       np.array([2.0]), s0=0.0, d0=0.0, speed=5.0, acceleration=0.0, slope=0.0,
                                       blend=5.0, steps=10, dt=0.1, substeps=4)
    np.testing.assert_array_equal(states[0, :, 2], np.full(10, below_pi))
    # the core's wrap is the oracle's: along a straight reference of constant heading h the yaw is h
    for h in np.concatenate([np.nextafter(edges, 0.0), np.nextafter(edges, np.inf), edges,
                             rng.choice([-1.0, 1.0], 300) * 10.0 ** rng.uniform(-20.0, 308.0, 300)]):
        states, _ = _riskcore.frenet_build(s, -s, z, np.full(40, h), z, np.array([5.0]), np.array([0.0]),
                                           np.array([2.0]), s0=0.0, d0=0.0, speed=5.0, acceleration=0.0, slope=0.0,
                                           blend=5.0, steps=2, dt=0.1, substeps=1)
        assert states[0, 0, 2] == _wrap_yaw(np.array([h]))[0], h
    yaws = np.concatenate([rng.uniform(-20.0, 20.0, 500_000),
                           rng.choice([-1.0, 1.0], 500_000) * 10.0 ** rng.uniform(-300.0, 308.0, 500_000),
                           edges, np.nextafter(edges, 0.0), np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf)])
    old, new = _floor_wrap(yaws), _wrap_yaw(yaws)
    assert np.all((new >= -np.pi) & (new < np.pi))
    kept = (old >= -np.pi) & (old < np.pi)
    np.testing.assert_array_equal(new[kept].view(np.int64), old[kept].view(np.int64))
    assert 0 < int((~kept).sum()) < yaws.size // 10

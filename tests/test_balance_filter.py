"""The balance filter keeps the ZMP of its own CoM trajectory inside the shrunk support polygon.

The ZMP is recomputed here from the filter's output CoM positions alone, by second differences
(``p = c - z_c/g c_ddot``), not taken from the filter. With the ZMP held over each step (the
filter's exact LIPM step) that estimate equals the mean of the two adjacent commanded ZMPs up to
a relative error ``eps = 2 (cosh(w dt) - 1) / (w dt)^2 - 1`` of ``|c - p|``, so the checks allow
``eps`` times the polygon's diameter (0.3 mm at 50 Hz, 0.08 mm at 100 Hz).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.balance import (
    BalanceFilter,
    BalanceFilterConfig,
    BalanceInputError,
    LiftOffGate,
    SupportPhase,
    SupportPolygon,
    zmp_from_com_trajectory,
)

CFG = BalanceFilterConfig()
OMEGA = math.sqrt(CFG.gravity_m_s2 / CFG.com_height_m)
LEFT = np.array([0.0, 0.05, 0.0])
RIGHT = np.array([0.0, -0.05, 0.0])
DOUBLE = SupportPolygon.from_feet(SupportPhase.DOUBLE, LEFT, RIGHT, frame="support")
LEFT_SOLE = SupportPolygon.from_foot("left", LEFT, frame="support")
RIGHT_SOLE = SupportPolygon.from_foot("right", RIGHT, frame="support")
D_MARGIN = max(CFG.zmp_margin_m, CFG.com_margin_m)


def fd_tolerance(dt: float, polygon: SupportPolygon) -> float:
    x = OMEGA * dt
    eps = 2.0 * (math.cosh(x) - 1.0) / (x * x) - 1.0
    v = polygon.vertices_m
    diameter = np.max(np.linalg.norm(v[:, None] - v[None, :], axis=-1))
    return eps * diameter + 1e-9


def run(filt, refs, polygons, dts, *, preview=False, residuals=None, targets=None):
    """Feed the filter tick by tick; returns the outputs and the tick times."""
    outs = []
    horizon = round(CFG.preview_horizon_s / dts[0])
    for k in range(len(dts)):
        window = refs[k + 1 : k + 1 + horizon] if preview else None
        outs.append(
            filt.step(
                refs[k],
                polygons[k],
                dts[k],
                residual_m=None if residuals is None else residuals[k],
                target_polygon=None if targets is None else targets[k],
                preview_m=window,
            )
        )
    times = np.concatenate([[0.0], np.cumsum(dts[:-1])])
    return outs, times


def fd_zmp(outs, times):
    com = np.array([o.com_m for o in outs])
    return zmp_from_com_trajectory(com, times, CFG.com_height_m, CFG.gravity_m_s2)


def assert_zmp_and_com_inside(outs, times, polygons, dt, *, skip=()):
    zmp_fd = fd_zmp(outs, times)
    for k, out in enumerate(outs):
        zmp_poly = polygons[k].shrink(CFG.zmp_margin_m)
        assert zmp_poly.contains(out.zmp_m, 1e-9), f"commanded ZMP outside at tick {k}"
        np.testing.assert_allclose(
            out.zmp_m,
            out.com_m - CFG.com_height_m / CFG.gravity_m_s2 * out.com_acceleration_m_s2,
            atol=1e-12,
        )
        assert polygons[k].shrink(D_MARGIN).contains(out.com_m, 1e-9), f"CoM outside at {k}"
        if 0 < k < len(outs) - 1 and k not in skip:
            # The second difference spans the step before (polygon k-1) and after (polygon k).
            depth = max(
                polygons[k - 1].shrink(CFG.zmp_margin_m).signed_distance(zmp_fd[k]),
                zmp_poly.signed_distance(zmp_fd[k]),
            )
            assert depth >= -fd_tolerance(dt, polygons[k]), f"ZMP {zmp_fd[k]} outside at tick {k}"


STEP_TARGETS = {
    "inside": np.array([0.03, 0.04]),
    "to_the_edge": np.array([0.114, 0.0]),  # on the front edge of the soles
    "far_outside": np.array([1.0, -2.0]),
}


@pytest.mark.parametrize("preview", [False, True], ids=["reactive", "preview"])
@pytest.mark.parametrize("rate_hz", [50, 100])
@pytest.mark.parametrize("target", list(STEP_TARGETS))
def test_step_change_keeps_zmp_and_com_inside(preview, rate_hz, target):
    dt = 1.0 / rate_hz
    n = 4 * rate_hz
    refs = np.zeros((n + 100, 2))
    refs[rate_hz // 2 :] = STEP_TARGETS[target]
    polygons = [DOUBLE] * n
    outs, times = run(BalanceFilter(), refs, polygons, [dt] * n, preview=preview)
    assert_zmp_and_com_inside(outs, times, polygons, dt)
    assert not any(o.state_reset for o in outs)
    # It settles where it may: the target, or its projection into the CoM region.
    settle = DOUBLE.shrink(D_MARGIN).project(STEP_TARGETS[target])
    np.testing.assert_allclose(outs[-1].com_m, settle, atol=1e-3)
    assert np.linalg.norm(outs[-1].com_velocity_m_s) < 1e-2
    if target != "inside":
        assert outs[-1].reference_projected
    # Demanding steps saturate the ZMP: the clamp or the DCM guard did work.
    if target == "far_outside":
        assert any(o.zmp_clamped or o.dcm_guard_active for o in outs)


def test_preview_anticipates_and_tracks_better():
    dt, n = 0.02, 200
    refs = np.zeros((n + 60, 2))
    refs[100:] = [0.04, 0.03]
    errors = {}
    for preview in (False, True):
        outs, _ = run(BalanceFilter(), refs, [DOUBLE] * n, [dt] * n, preview=preview)
        com = np.array([o.com_m for o in outs])
        errors[preview] = np.sum(np.linalg.norm(com - refs[:n], axis=1)) * dt
        if preview:
            assert com[99, 0] > 0.005  # moving before the step arrives
        else:
            np.testing.assert_array_equal(com[:100], 0.0)  # a reactive filter cannot
    assert errors[True] < 0.8 * errors[False]


def gated_scenario(rate_hz, preview):
    """Double -> left -> double -> right -> double with a lift-off gate; CoM reference between
    the feet throughout (the worst case: only the gate and the target move the CoM)."""
    dt = 1.0 / rate_hz
    requested = (
        [SupportPhase.DOUBLE] * rate_hz
        + [SupportPhase.LEFT] * (2 * rate_hz)
        + [SupportPhase.DOUBLE] * (3 * rate_hz // 2)
        + [SupportPhase.RIGHT] * (2 * rate_hz)
        + [SupportPhase.DOUBLE] * rate_hz
    )
    n = len(requested)
    refs = np.zeros((n + 100, 2))
    filt, gate = BalanceFilter(), LiftOffGate(margin_m=0.02)
    sole = {SupportPhase.LEFT: LEFT_SOLE, SupportPhase.RIGHT: RIGHT_SOLE}
    outs, polygons, phases, decisions = [], [], [], []
    horizon = round(CFG.preview_horizon_s / dt)
    for k in range(n):
        com = filt.com_m if filt.com_m is not None else refs[k]
        dcm = filt.dcm_m if filt.dcm_m is not None else refs[k]
        decision = gate.update(requested[k], com, LEFT_SOLE, RIGHT_SOLE, dcm_m=dcm)
        polygon = DOUBLE if decision.phase == SupportPhase.DOUBLE else sole[decision.phase]
        target = None if decision.com_target is None else sole[decision.com_target]
        window = refs[k + 1 : k + 1 + horizon] if preview else None
        outs.append(filt.step(refs[k], polygon, dt, target_polygon=target, preview_m=window))
        polygons.append(polygon)
        phases.append(decision.phase)
        decisions.append(decision)
    return dt, requested, outs, polygons, phases, decisions


@pytest.mark.parametrize("preview", [False, True], ids=["reactive", "preview"])
@pytest.mark.parametrize("rate_hz", [50, 100])
def test_gated_support_switches_keep_zmp_inside(rate_hz, preview):
    dt, requested, outs, polygons, phases, decisions = gated_scenario(rate_hz, preview)
    times = np.arange(len(outs)) * dt
    assert_zmp_and_com_inside(outs, times, polygons, dt)
    assert not any(o.state_reset for o in outs)
    # The robot went through both single supports, each only once the CoM and DCM were over
    # the stance foot, and no later than 1.5 s after the request.
    for side, sole in ((SupportPhase.LEFT, LEFT_SOLE), (SupportPhase.RIGHT, RIGHT_SOLE)):
        first_request = requested.index(side)
        first_lift = phases.index(side)
        assert first_lift > first_request
        assert all(decisions[k].waiting for k in range(first_request, first_lift))
        assert (first_lift - first_request) * dt < 1.5
        out = outs[first_lift]
        assert sole.shrink(0.02).contains(out.com_m) and sole.shrink(0.02).contains(out.dcm_m)
        # While waiting, the CoM moved toward the stance foot (monotonically in y).
        y = np.array([o.com_m[1] for o in outs[first_request:first_lift]])
        direction = 1.0 if side == SupportPhase.LEFT else -1.0
        assert np.all(direction * np.diff(y) >= -1e-12)
    assert phases[-1] == SupportPhase.DOUBLE


@pytest.mark.parametrize("rate_hz", [50, 100])
def test_ungated_switch_resets_and_recovers(rate_hz):
    dt = 1.0 / rate_hz
    n = 3 * rate_hz
    switch = rate_hz // 2
    polygons = [DOUBLE] * switch + [LEFT_SOLE] * (n - switch)
    refs = np.zeros((n, 2))  # CoM between the feet when the right foot "disappears"
    outs, times = run(BalanceFilter(), refs, polygons, [dt] * n)
    resets = [k for k, o in enumerate(outs) if o.state_reset]
    assert resets == [switch]  # said so, once
    com = np.array([o.com_m for o in outs])
    # The position stays continuous (no jump), the CoM converges into the new polygon...
    assert np.max(np.linalg.norm(np.diff(com, axis=0), axis=1)) < 0.4 * dt
    assert LEFT_SOLE.shrink(D_MARGIN).contains(com[-1], 1e-6)
    # ...and apart from the reset tick itself the ZMP stays inside the new polygon.
    zmp_fd = fd_zmp(outs, times)
    z_left = LEFT_SOLE.shrink(CFG.zmp_margin_m)
    assert all(z_left.contains(o.zmp_m, 1e-9) for o in outs[switch:])
    assert np.all(z_left.signed_distance(zmp_fd[switch + 1 : -1]) >= -fd_tolerance(dt, LEFT_SOLE))


def test_residual_is_bounded_and_cannot_push_out():
    dt, n = 0.02, 250
    refs = np.zeros((n, 2))
    big = np.tile([0.5, -0.5], (n, 1))
    outs, _ = run(BalanceFilter(), refs, [DOUBLE] * n, [dt] * n, residuals=big)
    bound = CFG.residual_bound_m
    assert all(o.residual_clipped for o in outs)
    np.testing.assert_array_equal(outs[-1].residual_m, [bound, -bound])
    np.testing.assert_allclose(outs[-1].com_m, [bound, -bound], atol=1e-4)
    # Within the bound the residual is used as given.
    small = np.tile([0.01, 0.005], (n, 1))
    outs, _ = run(BalanceFilter(), refs, [DOUBLE] * n, [dt] * n, residuals=small)
    assert not any(o.residual_clipped for o in outs)
    np.testing.assert_allclose(outs[-1].com_m, [0.01, 0.005], atol=1e-4)
    # At the edge of the polygon the residual cannot move the CoM or ZMP out.
    edge = np.tile([0.114, 0.098], (n, 1))
    outs, times = run(BalanceFilter(), edge, [DOUBLE] * n, [dt] * n, residuals=big * [1, -1])
    assert_zmp_and_com_inside(outs, times, [DOUBLE] * n, dt)
    # A NaN residual is rejected (zero used) and said so.
    out = BalanceFilter().step(np.zeros(2), DOUBLE, dt, residual_m=np.array([np.nan, 0.01]))
    assert out.residual_rejected
    np.testing.assert_array_equal(out.residual_m, [0.0, 0.0])


def test_nan_reference_is_held_and_flagged():
    dt, n = 0.02, 150
    t = np.arange(n) * dt
    refs = np.stack([0.03 * np.sin(2.0 * t), 0.02 * np.sin(3.0 * t)], axis=1)
    bad = refs.copy()
    bad[40:45] = np.nan
    bad[60, 1] = np.inf
    outs, times = run(BalanceFilter(), bad, [DOUBLE] * n, [dt] * n)
    held = [k for k, o in enumerate(outs) if o.reference_held]
    assert held == [40, 41, 42, 43, 44, 60]
    for k in held:
        np.testing.assert_array_equal(outs[k].reference_m, refs[k - 1 if k == 60 else 39])
    assert all(np.all(np.isfinite(o.com_m)) and np.all(np.isfinite(o.zmp_m)) for o in outs)
    assert_zmp_and_com_inside(outs, times, [DOUBLE] * n, dt)
    # Never a valid reference: start at the polygon's centroid.
    first = BalanceFilter().step(np.array([np.nan, np.nan]), LEFT_SOLE, dt)
    assert first.reference_held
    np.testing.assert_allclose(first.com_m, LEFT_SOLE.centroid_m)


def test_bad_arguments_raise_precise_errors():
    filt = BalanceFilter()
    with pytest.raises(BalanceInputError, match="dt_s"):
        filt.step(np.zeros(2), DOUBLE, 0.0)
    with pytest.raises(BalanceInputError, match="dt_s"):
        filt.step(np.zeros(2), DOUBLE, float("nan"))
    with pytest.raises(BalanceInputError, match="com_reference_m"):
        filt.step(np.zeros(3), DOUBLE, 0.02)
    with pytest.raises(BalanceInputError, match="polygon"):
        filt.step(np.zeros(2), DOUBLE.vertices_m, 0.02)
    with pytest.raises(BalanceInputError, match="preview_m"):
        filt.step(np.zeros(2), DOUBLE, 0.02, preview_m=np.zeros(5))
    with pytest.raises(BalanceInputError, match="zmp_margin_m"):
        BalanceFilterConfig(zmp_margin_m=-0.01)
    # The failed calls changed nothing: the filter still starts fresh.
    assert filt.com_m is None


def test_rate_changes_between_50_and_100_hz():
    dts = [0.02] * 50 + [0.01] * 100 + [0.02] * 50 + [0.01] * 100
    times = np.concatenate([[0.0], np.cumsum(dts[:-1])])
    refs = np.stack([0.025 * np.sin(3.0 * times), 0.05 * np.sin(2.0 * times)], axis=1)
    refs = np.concatenate([refs, np.repeat(refs[-1:], 80, axis=0)])
    outs, times = run(BalanceFilter(), refs, [DOUBLE] * len(dts), dts)
    assert not any(o.state_reset for o in outs)
    # The three-point second difference is only first order where the step changes: skip there.
    junctions = {k for k in range(1, len(dts)) if dts[k] != dts[k - 1]}
    assert_zmp_and_com_inside(outs, times, [DOUBLE] * len(dts), 0.02, skip=junctions)
    # Tracking (of the reference as projected into the CoM region) is alike at both rates.
    err = np.linalg.norm([o.com_m - o.reference_m for o in outs], axis=1)
    assert np.max(err[50:]) < 0.01
    assert np.mean(err[50:150]) == pytest.approx(np.mean(err[200:300]), rel=0.3)


def test_deterministic():
    dt, n = 0.02, 120
    rng = np.random.default_rng(7)
    refs = np.cumsum(rng.normal(0.0, 0.01, (n + 40, 2)), axis=0)
    res = rng.normal(0.0, 0.03, (n, 2))
    a, _ = run(BalanceFilter(), refs, [DOUBLE] * n, [dt] * n, residuals=res, preview=True)
    b, _ = run(BalanceFilter(), refs, [DOUBLE] * n, [dt] * n, residuals=res, preview=True)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.com_m, y.com_m)
        np.testing.assert_array_equal(x.zmp_m, y.zmp_m)


def test_change_frame_carries_the_state():
    dt, n, k0 = 0.02, 150, 60
    t = np.arange(n) * dt
    refs = np.stack([0.04 * np.sin(2.5 * t), 0.03 * np.cos(2.0 * t)], axis=1)
    plain, _ = run(BalanceFilter(), refs, [DOUBLE] * n, [dt] * n)
    # Same motion, but from tick k0 everything is given in a frame F (world in F: pose_wf).
    pose_wf = np.array([0.2, -0.1, 0.6])
    c, s = math.cos(0.6), math.sin(0.6)
    rot = np.array([[c, -s], [s, c]])
    double_f = DOUBLE.transformed(pose_wf, frame="F")
    filt = BalanceFilter()
    for k in range(n):
        if k == k0:
            filt.change_frame(pose_wf)
        if k < k0:
            out = filt.step(refs[k], DOUBLE, dt)
            np.testing.assert_allclose(out.com_m, plain[k].com_m, atol=1e-12)
        else:
            out = filt.step(rot @ refs[k] + pose_wf[:2], double_f, dt)
            np.testing.assert_allclose(out.com_m, rot @ plain[k].com_m + pose_wf[:2], atol=1e-9)
            np.testing.assert_allclose(out.zmp_m, rot @ plain[k].zmp_m + pose_wf[:2], atol=1e-9)


def test_a_polygon_smaller_than_its_margins_collapses_to_a_point():
    tiny = SupportPolygon([[0.0, 0.0], [0.02, 0.0], [0.02, 0.02], [0.0, 0.02]])
    outs, _ = run(BalanceFilter(), np.full((50, 2), 0.3), [tiny] * 50, [0.02] * 50)
    assert all(o.polygon_collapsed for o in outs)
    np.testing.assert_allclose(outs[-1].com_m, [0.01, 0.01], atol=1e-9)
    np.testing.assert_allclose(outs[-1].zmp_m, [0.01, 0.01], atol=1e-9)


foot_xy = st.floats(-0.15, 0.15, allow_nan=False)
yaw = st.floats(-0.6, 0.6, allow_nan=False)
ref_xy = st.floats(-0.5, 0.5, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    left=st.tuples(foot_xy, foot_xy, yaw),
    right=st.tuples(foot_xy, foot_xy, yaw),
    phase=st.sampled_from(list(SupportPhase)),
    jumps=st.lists(st.tuples(ref_xy, ref_xy), min_size=1, max_size=4),
    residual=st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)),
    rate_hz=st.sampled_from([50, 100]),
    preview=st.booleans(),
)
def test_any_feet_and_references_keep_zmp_and_com_inside(
    left, right, phase, jumps, residual, rate_hz, preview
):
    polygon = SupportPolygon.from_feet(phase, np.array(left), np.array(right))
    dt = 1.0 / rate_hz
    n = rate_hz  # one second, the reference jumping between the listed points
    refs = np.repeat(np.array(jumps), -(-(n + 80) // len(jumps)), axis=0)[: n + 80]
    residuals = np.tile(residual, (n, 1))
    outs, times = run(
        BalanceFilter(), refs, [polygon] * n, [dt] * n, preview=preview, residuals=residuals
    )
    assert not any(o.state_reset for o in outs)  # started inside, never left the viable set
    assert_zmp_and_com_inside(outs, times, [polygon] * n, dt)
    assert all(np.all(np.abs(o.residual_m) <= CFG.residual_bound_m) for o in outs)

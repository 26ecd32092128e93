"""Eq. 11: exact with exact AP estimates for any placement; invariant under moving the world;
covariance symmetric PSD; multi-AP fusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.estimation.relative import FrameView, RelativeFix, fuse, locate_neighbor, relative_position, rot

coord = st.floats(-10, 10, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False)


def _view(start: np.ndarray, heading: float, world_pt: np.ndarray, ap_world: np.ndarray, var: float = 0.0):
    """A robot with frame (start, heading) at ``world_pt``: what it would share."""
    to_frame = rot(-heading)
    return (to_frame @ (ap_world - start), to_frame @ (world_pt - start), heading, var)


@settings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord, coord, coord, coord, coord, angle, angle, coord, coord)
def test_exact_when_ap_estimates_exact(ax, ay, si_x, si_y, sj_x, sj_y, pj_x, pj_y, hi, hj, dx, dy) -> None:
    ap = np.array([ax, ay])
    si, sj = np.array([si_x, si_y]), np.array([sj_x, sj_y])
    pj_world = np.array([pj_x, pj_y])
    a_i, _, _, _ = _view(si, hi, si, ap)
    a_j, p_j, _, _ = _view(sj, hj, pj_world, ap)
    p, _cov = relative_position(a_i, 0.0, a_j, 0.0, p_j, hi, hj)
    truth = rot(-hi) @ (pj_world - si)
    np.testing.assert_allclose(p, truth, atol=1e-9)
    # moving the whole world (AP, starts, robot) by (dx, dy) changes nothing
    shift = np.array([dx, dy])
    a_i2, _, _, _ = _view(si + shift, hi, si + shift, ap + shift)
    a_j2, p_j2, _, _ = _view(sj + shift, hj, pj_world + shift, ap + shift)
    p2, _ = relative_position(a_i2, 0.0, a_j2, 0.0, p_j2, hi, hj)
    np.testing.assert_allclose(p2, p, atol=1e-8)


@given(st.floats(0, 4), st.floats(0, 4), st.floats(0, 0.5), coord, coord, angle, angle)
def test_covariance_symmetric_psd(vi, vj, hv, x, y, hi, hj) -> None:
    _, cov = relative_position(np.zeros(2), vi, np.array([1.0, 2.0]), vj, np.array([x, y]), hi, hj, hv)
    np.testing.assert_allclose(cov, cov.T)
    assert np.linalg.eigvalsh(cov).min() >= -1e-9
    # isotropic AP variances rotate into isotropic covariance
    _, c0 = relative_position(np.zeros(2), vi, np.zeros(2), vj, np.zeros(2), hi, hj, 0.0)
    np.testing.assert_allclose(c0, (vi + vj) * np.eye(2), atol=1e-12)


def test_fusion_weights_by_inverse_covariance() -> None:
    p, S = fuse([(np.array([0.0, 0.0]), np.eye(2) * 1.0), (np.array([1.0, 0.0]), np.eye(2) * 3.0)])
    np.testing.assert_allclose(p, [0.25, 0.0])
    np.testing.assert_allclose(S, np.eye(2) * 0.75)


def test_locate_neighbor_uses_common_aps_only() -> None:
    S = 0.01 * np.eye(2)
    me = FrameView({"a": ((1.0, 0.0), S), "b": ((0.0, 1.0), S)}, (0.0, 0.0), 0.0)
    peer = FrameView({"b": ((0.0, 1.0), S), "c": ((5.0, 5.0), S)}, (0.5, 0.0), 0.0)
    fix = locate_neighbor(me, peer)
    assert fix is not None and fix.aps_used == ("b",)
    np.testing.assert_allclose(fix.position, (0.5, 0.0))
    assert locate_neighbor(me, FrameView({"z": ((0, 0), np.eye(2))}, (0, 0), 0)) is None


def test_peer_by_peer_eq11_matches_the_array_form() -> None:
    """locate_neighbors (plain floats, peer by peer) against relative_position and fuse (arrays):
    the same maths, one to rounding, for one AP and several, with heading variance."""
    from agents.estimation.relative import locate_neighbors

    rng = np.random.default_rng(5)

    def spd() -> np.ndarray:
        a = rng.normal(size=(2, 2)) * 0.2
        return a @ a.T + 0.01 * np.eye(2)

    me = FrameView({"a": ((0.3, -0.2), spd()), "b": ((1.0, 0.5), spd())}, (0.1, 0.2), 0.4, 0.01)
    peers = {f"r{k}": FrameView({ap: (tuple(rng.normal(size=2)), spd()) for ap in aps},
                                tuple(rng.normal(size=2)), float(rng.uniform(-3, 3)), 0.02)
             for k, aps in enumerate([("a",), ("a", "b"), ("b",), ("a", "b"), ("z",)], start=1)}
    got = locate_neighbors(me, peers)
    assert set(got) == {"r1", "r2", "r3", "r4"}  # r5 shares no AP
    for rid, fix in got.items():
        peer = peers[rid]
        per_ap = [relative_position(np.array(me.ap[ap][0]), np.asarray(me.ap[ap][1]), np.array(peer.ap[ap][0]),
                                    np.asarray(peer.ap[ap][1]), np.array(peer.position), me.frame_heading,
                                    peer.frame_heading, me.heading_var + peer.heading_var)
                  for ap in fix.aps_used]
        p, S = fuse(per_ap)
        assert fix.aps_used == tuple(sorted(set(me.ap) & set(peer.ap)))
        np.testing.assert_allclose(fix.position, p, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fix.cov, S, rtol=1e-12, atol=1e-12)
    assert len({f.aps_used for f in got.values()}) == 3  # one AP, the other, and both fused


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_fix_knows_whether_every_number_is_finite(bad: float) -> None:
    ok = RelativeFix((1e308, 1e308), ((1e308, 0.0), (0.0, 1e308)), ("ap0",))
    assert ok.finite  # large is not infinite (a sum of them would be)
    for k in range(6):
        v = [1.0, 2.0, 0.5, 0.1, 0.1, 0.4]
        v[k] = bad
        fix = RelativeFix((v[0], v[1]), ((v[2], v[3]), (v[4], v[5])), ("ap0",))
        assert not fix.finite, k

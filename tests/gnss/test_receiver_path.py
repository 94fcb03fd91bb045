"""The one receiver-position interpolator (gnss/receiver_path.py): exact on constant-acceleration
motion, continuous velocity, the tracker's aiding arithmetic, extrapolation at the ends."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.gnss.receiver_path import ReceiverPath
from spin_att_nodes.io.convert import ReceiverState


def _state(t: float, r: np.ndarray, v: np.ndarray) -> ReceiverState:
    return ReceiverState(t, r, v, 0.0, 0.0, np.eye(3), np.eye(3))


def _ballistic(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r0, v0, a = np.array([1.0e6, -2.0e6, 6.3e6]), np.array([120.0, -35.0, 900.0]), np.array([0.4, -0.2, -9.6])
    dt = t[:, None]
    return r0 + v0 * dt + 0.5 * a * dt**2, v0 + a * dt


def test_constant_acceleration_is_reproduced_between_and_beyond_the_solutions() -> None:
    t_nav = np.arange(5.0)
    r, v = _ballistic(t_nav)
    path = ReceiverPath.from_states([_state(t, r[k], v[k]) for k, t in reversed(list(enumerate(t_nav)))])
    np.testing.assert_array_equal(path.t_gps_s, t_nav)  # sorted by time
    t = np.array([-0.7, 0.0, 0.25, 1.5, 3.999, 4.0, 5.3])
    pos, vel, acc = path.state_ecef(t)
    r_true, v_true = _ballistic(t)
    np.testing.assert_allclose(pos, r_true, rtol=0, atol=1e-6)
    np.testing.assert_allclose(vel, v_true, rtol=0, atol=1e-9)
    np.testing.assert_allclose(acc, np.tile([0.4, -0.2, -9.6], (t.size, 1)), atol=1e-9)
    np.testing.assert_array_equal(path.position_ecef_m_at(t), pos)
    assert path.state_ecef(1.5)[0].shape == (3,)


def test_velocity_is_linear_between_solutions_and_position_dead_reckoned_from_the_earlier() -> None:
    states = [_state(10.0, np.array([100.0, 0, 0]), np.array([5.0, 0, 0])),
              _state(11.0, np.array([106.0, 0, 0]), np.array([7.0, 0, 0]))]
    pos, vel, acc = ReceiverPath.from_states(states).state_ecef(np.array([10.25, 9.0, 12.0]))
    # a = 2 m/s^2 from the velocities; r = 100 + 5 dt + dt^2 from the solution at t = 10
    np.testing.assert_allclose(pos[:, 0], [100 + 5 * 0.25 + 0.25**2, 100 - 5 + 1, 100 + 10 + 4])
    np.testing.assert_allclose(vel[:, 0], [5.5, 3.0, 9.0])
    np.testing.assert_allclose(acc[:, 0], 2.0)


def test_one_solution_gives_constant_velocity() -> None:
    path = ReceiverPath.from_states([_state(3.0, np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, -1.0]))])
    pos, vel, acc = path.state_ecef(np.array([2.0, 5.0]))
    np.testing.assert_allclose(pos, [[0.5, 2.0, 4.0], [2.0, 2.0, 1.0]])
    np.testing.assert_allclose(vel, [[0.5, 0.0, -1.0]] * 2)
    assert not acc.any()


def test_the_tracker_aiding_arithmetic_is_kept_bit_for_bit() -> None:
    """The tracker's former inline interpolation (kept here as the reference) gives the same bits."""
    rng = np.random.default_rng(7)
    t_nav = np.arange(0.0, 8.0) + 1.0e9
    states = [_state(t, rng.normal(0, 7e6, 3), rng.normal(0, 1e3, 3)) for t in t_nav]
    path = ReceiverPath.from_states(states)
    for t in [t_nav[0] - 0.3, t_nav[2] + 0.4567, t_nav[-1] + 0.2]:
        i = min(max(int(np.searchsorted(t_nav, t)), 1), len(states) - 1)
        s0, s1 = states[i - 1], states[i]
        acc = (s1.velocity_ecef_m_s - s0.velocity_ecef_m_s) / (s1.t_gps_s - s0.t_gps_s)
        dt = t - s0.t_gps_s
        ref = s0.position_ecef_m + s0.velocity_ecef_m_s * dt + 0.5 * acc * dt**2
        pos, vel, got_acc = path.state_ecef(t)
        np.testing.assert_array_equal(pos, ref)
        np.testing.assert_array_equal(vel, s0.velocity_ecef_m_s + acc * dt)
        np.testing.assert_array_equal(got_acc, acc)


def test_empty_path_is_refused() -> None:
    with pytest.raises(ValueError, match="receiver_path"):
        ReceiverPath.from_states([])

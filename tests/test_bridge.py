"""Tests for lerobot_chronos.bridge: clock, schedule, reference bridge, target field, integrator, f_psi."""

import pytest
import torch

from lerobot_chronos.bridge import (
    AccelerationField,
    bridge_time_grid,
    cubic_clock,
    cubic_clock_accel,
    cubic_clock_rate,
    first_order_sigma,
    first_order_sigma_rate,
    integrate_bridge,
    noisy_bridge_state,
    quartic_sigma,
    quartic_sigma_rate,
    reference_bridge,
    sinusoidal_embedding,
    target_acceleration,
)

F64 = torch.float64


def _chunks(b=3, h=4, a=2, seed=0, dtype=F64):
    g = torch.Generator().manual_seed(seed)
    q0 = torch.randn(b, h, a, generator=g, dtype=dtype)
    q1 = torch.randn(b, h, a, generator=g, dtype=dtype)
    return q0, q1


def _central_difference(fn, s, eps=1e-6):
    return (fn(s + eps) - fn(s - eps)) / (2 * eps)


def _symplectic_euler(field, q0, nodes):
    """Slow reference: the update of alg. inference on an explicit list of bridge times."""
    ds = 1.0 / len(nodes)
    q, v = q0, torch.zeros_like(q0)
    for s_r in nodes:
        a = field(q, v, torch.full((q0.shape[0],), float(s_r), dtype=q0.dtype))
        v = v + ds * a
        q = q + ds * v
    return q


# Schedules.


def test_cubic_clock_closed_forms():
    s = torch.tensor([0.0, 0.25, 0.5, 1.0], dtype=F64)
    torch.testing.assert_close(cubic_clock(s), torch.tensor([0.0, 0.15625, 0.5, 1.0], dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(cubic_clock_rate(s), torch.tensor([0.0, 1.125, 1.5, 0.0], dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(cubic_clock_accel(s), torch.tensor([6.0, 3.0, 0.0, -6.0], dtype=F64), atol=0, rtol=0)


def test_cubic_clock_derivatives_match_finite_differences():
    s = torch.linspace(0.0, 1.0, 21, dtype=F64)
    torch.testing.assert_close(cubic_clock_rate(s), _central_difference(cubic_clock, s), atol=1e-8, rtol=0)
    torch.testing.assert_close(cubic_clock_accel(s), _central_difference(cubic_clock_rate, s), atol=1e-8, rtol=0)


def test_quartic_sigma_boundary_and_peak():
    s = torch.tensor([0.0, 0.25, 0.5, 1.0], dtype=F64)
    torch.testing.assert_close(quartic_sigma(s, 0.03), torch.tensor([0.0, 0.016875, 0.03, 0.0], dtype=F64))
    torch.testing.assert_close(quartic_sigma_rate(s, 0.03), torch.tensor([0.0, 0.09, 0.0, 0.0], dtype=F64))
    dense = torch.linspace(0.0, 1.0, 101, dtype=F64)
    assert quartic_sigma(dense, 0.03).max().item() == pytest.approx(0.03, abs=1e-15)  # peak at s = 1/2


def test_quartic_sigma_rate_matches_finite_differences():
    s = torch.linspace(0.0, 1.0, 21, dtype=F64)
    fd = _central_difference(lambda u: quartic_sigma(u, 0.7), s)
    torch.testing.assert_close(quartic_sigma_rate(s, 0.7), fd, atol=1e-8, rtol=0)


@pytest.mark.parametrize("fn", [quartic_sigma, quartic_sigma_rate])
def test_negative_sigma_max_raises(fn):
    with pytest.raises(ValueError, match="sigma_max must be >= 0"):
        fn(torch.tensor([0.5]), -0.1)


def test_first_order_sigma_closed_forms_and_nonzero_endpoint_rate():
    s = torch.tensor([0.0, 0.25, 0.5, 1.0], dtype=F64)
    torch.testing.assert_close(first_order_sigma(s, 0.03), torch.tensor([0.0, 0.0225, 0.03, 0.0], dtype=F64))
    torch.testing.assert_close(first_order_sigma_rate(s, 0.03), torch.tensor([0.12, 0.06, 0.0, -0.12], dtype=F64))
    dense = torch.linspace(0.0, 1.0, 101, dtype=F64)
    assert first_order_sigma(dense, 0.03).max().item() == pytest.approx(0.03, abs=1e-15)  # same peak as quartic
    fd = _central_difference(lambda u: first_order_sigma(u, 0.7), dense)
    torch.testing.assert_close(first_order_sigma_rate(dense, 0.7), fd, atol=1e-8, rtol=0)


# Reference bridge, noisy state, target acceleration.


def test_reference_bridge_at_zero_half_one():
    q0, q1 = _chunks()
    delta = q1 - q0
    s = torch.tensor([0.0, 0.5, 1.0], dtype=F64)  # one bridge time per sample
    q_ref, v_ref, a_spline = reference_bridge(q0, q1, s)
    assert q_ref.shape == v_ref.shape == a_spline.shape == (3, 4, 2)
    torch.testing.assert_close(q_ref[0], q0[0])
    torch.testing.assert_close(q_ref[1], (q0[1] + q1[1]) / 2)
    torch.testing.assert_close(q_ref[2], q1[2])
    torch.testing.assert_close(v_ref[0], torch.zeros_like(q0[0]))
    torch.testing.assert_close(v_ref[1], 1.5 * delta[1])
    torch.testing.assert_close(v_ref[2], torch.zeros_like(q0[0]))
    torch.testing.assert_close(a_spline[0], 6.0 * delta[0])
    torch.testing.assert_close(a_spline[1], torch.zeros_like(q0[0]))
    torch.testing.assert_close(a_spline[2], -6.0 * delta[2])


def test_reference_velocity_and_acceleration_are_derivatives():
    q0, q1 = _chunks()
    s = torch.tensor([0.1, 0.45, 0.9], dtype=F64)
    eps = 1e-6
    _, v_ref, a_spline = reference_bridge(q0, q1, s)
    q_plus, v_plus, _ = reference_bridge(q0, q1, s + eps)
    q_minus, v_minus, _ = reference_bridge(q0, q1, s - eps)
    torch.testing.assert_close(v_ref, (q_plus - q_minus) / (2 * eps), atol=1e-8, rtol=0)
    torch.testing.assert_close(a_spline, (v_plus - v_minus) / (2 * eps), atol=1e-8, rtol=0)


def test_target_acceleration_on_reference_path_is_spline():
    q0, q1 = _chunks()
    s = torch.tensor([0.0, 0.3, 0.8], dtype=F64)
    q_ref, v_ref, a_spline = reference_bridge(q0, q1, s)
    torch.testing.assert_close(target_acceleration(q_ref, v_ref, s, q0, q1, kp=4.0, kd=4.0), a_spline)


def test_target_acceleration_hand_computed_off_path():
    # q0 = 0, q1 = 2 (delta = 2), scalar chunks.
    q0 = torch.zeros(2, 1, 1, dtype=F64)
    q1 = torch.full((2, 1, 1), 2.0, dtype=F64)
    s = torch.tensor([0.5, 0.25], dtype=F64)
    q = torch.tensor([0.5, 0.0], dtype=F64).view(2, 1, 1)
    v = torch.tensor([1.0, 0.0], dtype=F64).view(2, 1, 1)
    # s = 0.5:  q_ref = 1, v_ref = 3, a = 0     -> 0 + 4 (1 - 0.5) + 3 (3 - 1) = 8
    # s = 0.25: q_ref = 0.3125, v_ref = 2.25, a = 6 -> 6 + 4 * 0.3125 + 3 * 2.25 = 14
    out = target_acceleration(q, v, s, q0, q1, kp=4.0, kd=3.0)
    torch.testing.assert_close(out.flatten(), torch.tensor([8.0, 14.0], dtype=F64), atol=1e-14, rtol=0)


def test_noisy_bridge_state_endpoints_are_noise_free():
    q0, q1 = _chunks()
    noise = 100.0 * torch.randn(q0.shape, generator=torch.Generator().manual_seed(1), dtype=F64)
    s = torch.tensor([0.0, 1.0, 0.0], dtype=F64)
    q_s, v_s = noisy_bridge_state(q0, q1, s, noise, sigma_max=0.5)
    torch.testing.assert_close(q_s[0], q0[0], atol=0, rtol=0)
    torch.testing.assert_close(q_s[1], q1[1], atol=1e-13, rtol=0)
    torch.testing.assert_close(q_s[2], q0[2], atol=0, rtol=0)
    torch.testing.assert_close(v_s, torch.zeros_like(v_s), atol=0, rtol=0)


def test_first_order_schedule_anchors_positions_but_injects_endpoint_velocity():
    """The first-order ablation keeps sigma(0) = sigma(1) = 0 and breaks sigma_dot(0) = sigma_dot(1) = 0 of
    eq. noise_boundary: the noisy state starts at q0 and ends at q1 with a random velocity +-4 sigma_max eps."""
    q0, q1 = _chunks()
    noise = torch.randn(q0.shape, generator=torch.Generator().manual_seed(1), dtype=F64)
    s = torch.tensor([0.0, 1.0, 0.5], dtype=F64)
    q_s, v_s = noisy_bridge_state(q0, q1, s, noise, sigma_max=0.03, schedule="first_order")
    torch.testing.assert_close(q_s[0], q0[0], atol=0, rtol=0)
    torch.testing.assert_close(q_s[1], q1[1], atol=1e-13, rtol=0)
    torch.testing.assert_close(v_s[0], 0.12 * noise[0], atol=1e-15, rtol=0)
    torch.testing.assert_close(v_s[1], -0.12 * noise[1], atol=1e-15, rtol=0)
    q_ref, v_ref, _ = reference_bridge(q0, q1, s)
    torch.testing.assert_close(q_s[2], q_ref[2] + 0.03 * noise[2])  # the same peak as the quartic schedule
    _, v_quartic = noisy_bridge_state(q0, q1, s, noise, sigma_max=0.03)
    torch.testing.assert_close(v_quartic[:2], torch.zeros_like(v_quartic[:2]), atol=0, rtol=0)
    with pytest.raises(ValueError, match="schedule must be one of \\['first_order', 'quartic'\\], got 'linear'"):
        noisy_bridge_state(q0, q1, s, noise, sigma_max=0.03, schedule="linear")


def test_noisy_bridge_state_uses_the_same_noise_in_both():
    q0, q1 = _chunks()
    noise = torch.randn(q0.shape, generator=torch.Generator().manual_seed(2), dtype=F64)
    s = torch.tensor([0.25, 0.5, 0.25], dtype=F64)
    q_s, v_s = noisy_bridge_state(q0, q1, s, noise, sigma_max=0.03)
    q_ref, v_ref, _ = reference_bridge(q0, q1, s)
    torch.testing.assert_close(q_s[0], q_ref[0] + 0.016875 * noise[0])
    torch.testing.assert_close(v_s[0], v_ref[0] + 0.09 * noise[0])
    torch.testing.assert_close(q_s[1], q_ref[1] + 0.03 * noise[1])  # sigma(1/2) = sigma_max
    torch.testing.assert_close(v_s[1], v_ref[1])  # sigma_dot(1/2) = 0


# Time grid and integrator.


def test_bridge_time_grid_values():
    torch.testing.assert_close(bridge_time_grid(1, dtype=F64), torch.tensor([5 / 12], dtype=F64))
    expected = (torch.arange(5, dtype=F64) + 17 / 36) / 5
    torch.testing.assert_close(bridge_time_grid(5, dtype=F64), expected, atol=1e-15, rtol=0)
    grid = bridge_time_grid(40)
    assert grid.shape == (40,) and grid.dtype == torch.get_default_dtype()
    assert 0.0 < grid.min().item() and grid.max().item() < 1.0
    # Between the left-endpoint and the midpoint grids, within Delta s / 36 of the midpoints for N >= 5.
    mid = (torch.arange(40, dtype=F64) + 0.5) / 40
    assert ((mid - bridge_time_grid(40, dtype=F64)) * 40).max().item() < 1 / 36


def test_left_grid_is_the_reference_codes_and_unknown_grids_are_refused():
    torch.testing.assert_close(bridge_time_grid(5, "left", dtype=F64), torch.arange(5, dtype=F64) / 5, atol=0, rtol=0)
    with pytest.raises(ValueError, match="grid must be one of \\['exact_landing', 'left'\\], got 'mid'"):
        bridge_time_grid(5, "mid")


@pytest.mark.parametrize("n_steps", [0, -3, 2.0])
def test_bad_n_steps_raises(n_steps):
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        bridge_time_grid(n_steps)
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        integrate_bridge(lambda q, v, s: torch.zeros_like(q), torch.zeros(1, 2, 1), n_steps)


def test_integrate_bridge_matches_slow_reference_and_calls_field_on_the_grid():
    q0, q1 = _chunks()
    seen = []

    def field(q, v, s):
        assert q.shape == v.shape == (3, 4, 2) and s.shape == (3,)
        seen.append(s[0].item())
        return target_acceleration(q, v, s, q0, q1, kp=4.0, kd=4.0)

    out = integrate_bridge(field, q0, 5)
    torch.testing.assert_close(torch.tensor(seen, dtype=F64), bridge_time_grid(5, dtype=F64), atol=0, rtol=0)
    ref = _symplectic_euler(
        lambda q, v, s: target_acceleration(q, v, s, q0, q1, 4.0, 4.0), q0, bridge_time_grid(5, dtype=F64).tolist()
    )
    torch.testing.assert_close(out, ref, atol=0, rtol=0)


@pytest.mark.parametrize("n_steps", [1, 2, 5, 10, 20, 40])
def test_integrate_spline_field_lands_on_q1(n_steps):
    q0, q1 = _chunks()
    out = integrate_bridge(lambda q, v, s: target_acceleration(q, v, s, q0, q1, 0.0, 0.0), q0, n_steps)
    torch.testing.assert_close(out, q1, atol=1e-12, rtol=0)


def test_integrate_spline_field_lands_on_q1_in_float32():
    q0, q1 = _chunks(dtype=torch.float32)
    out = integrate_bridge(lambda q, v, s: target_acceleration(q, v, s, q0, q1, 0.0, 0.0), q0, 5)
    torch.testing.assert_close(out, q1, atol=1e-5, rtol=0)


@pytest.mark.parametrize("n_steps", [2, 5, 10, 20, 40])
def test_left_and_mid_endpoint_grids_miss_q1(n_steps):
    """Why our grid: left endpoints (the reference code) overshoot, midpoints fall Delta / N^2 short."""
    q0, q1 = _chunks()
    delta = q1 - q0
    spline = lambda q, v, s: target_acceleration(q, v, s, q0, q1, 0.0, 0.0)  # noqa: E731
    left = _symplectic_euler(spline, q0, [r / n_steps for r in range(n_steps)])
    mid = _symplectic_euler(spline, q0, [(r + 0.5) / n_steps for r in range(n_steps)])
    lands_left = (n_steps + 1) * (n_steps + 2) / n_steps**2  # 1.68 at N = 5
    torch.testing.assert_close(left, q0 + lands_left * delta)
    torch.testing.assert_close(mid, q0 + (1.0 - 1.0 / n_steps**2) * delta)
    if n_steps == 5:
        torch.testing.assert_close(left, q0 + 1.68 * delta)


@pytest.mark.parametrize("n_steps", [1, 5, 15])
def test_integrate_on_the_left_grid_overshoots_as_the_reference_code(n_steps):
    q0, q1 = _chunks()
    spline = lambda q, v, s: target_acceleration(q, v, s, q0, q1, 0.0, 0.0)  # noqa: E731
    out = integrate_bridge(spline, q0, n_steps, grid="left")
    torch.testing.assert_close(out, _symplectic_euler(spline, q0, [r / n_steps for r in range(n_steps)]), atol=0, rtol=0)
    torch.testing.assert_close(out, q0 + (1 + 1 / n_steps) * (1 + 2 / n_steps) * (q1 - q0))  # 6 delta at N = 1


def test_integrate_with_pd_terms_error_is_small_and_pinned():
    """Kp = Kd = 4: not exact (f sees a velocity about half a step behind s_r); first order in 1/N."""
    q0 = torch.zeros(1, 1, 1, dtype=F64)
    q1 = torch.ones(1, 1, 1, dtype=F64)  # delta = 1, so the error is relative
    pd = lambda q, v, s: target_acceleration(q, v, s, q0, q1, 4.0, 4.0)  # noqa: E731
    errors = {n: (integrate_bridge(pd, q0, n) - q1).item() for n in (5, 10, 20, 40, 80, 160)}
    expected = {
        5: -0.0238208100, 10: 0.0032180376, 20: 0.0048695081, 40: 0.0032039989, 80: 0.0017896254, 160: 0.0009411930,
    }
    for n, value in expected.items():
        assert errors[n] == pytest.approx(value, abs=1e-9), n
    assert abs(errors[5]) < 0.025  # against 0.68 for the reference code without PD terms
    left5 = (_symplectic_euler(pd, q0, [r / 5 for r in range(5)]) - q1).item()
    assert left5 == pytest.approx(0.1029417, abs=1e-6)  # left endpoints with the same PD terms
    assert abs(errors[5]) < abs(left5) / 4
    assert errors[20] > errors[40] > errors[80] > errors[160] > 0  # asymptotic regime: halves with N


# Learned field.


def test_sinusoidal_embedding_at_zero_and_shape():
    emb = sinusoidal_embedding(torch.tensor([0.0, 0.3]), 8)
    assert emb.shape == (2, 8)
    torch.testing.assert_close(emb[0], torch.tensor([0.0] * 4 + [1.0] * 4), atol=0, rtol=0)
    assert emb[1, 0].item() == pytest.approx(torch.sin(torch.tensor(0.3)).item())  # lowest frequency is 1
    with pytest.raises(ValueError, match="dim must be even"):
        sinusoidal_embedding(torch.tensor([0.0]), 7)


def _field_inputs(b=3, h=6, a=2, token_dim=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randn(b, h, a, generator=g),
        torch.randn(b, h, a, generator=g),
        torch.rand(b, generator=g),
        torch.randn(b, token_dim, generator=g),
    )


def test_acceleration_field_is_zero_at_init_with_right_shape():
    torch.manual_seed(0)
    field = AccelerationField(action_dim=2, horizon=6, token_dim=5, hidden_dim=16)
    out = field(*_field_inputs())
    assert out.shape == (3, 6, 2)
    torch.testing.assert_close(out, torch.zeros(3, 6, 2), atol=0, rtol=0)


def test_acceleration_field_gradients_reach_every_parameter():
    torch.manual_seed(0)
    field = AccelerationField(action_dim=2, horizon=6, token_dim=5, hidden_dim=16)
    q, v, s, x = _field_inputs()
    target = torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(3))
    loss = (field(q, v, s, x) - target).square().mean()
    loss.backward()
    # Zero-initialised output: at first only the output layer gets a gradient ...
    assert field.out.weight.grad.abs().sum() > 0 and field.out.bias.grad.abs().sum() > 0
    assert field.lift.weight.grad.abs().sum() == 0
    torch.optim.SGD(field.parameters(), lr=0.1).step()
    field.zero_grad()
    (field(q, v, s, x) - target).square().mean().backward()
    # ... after one step, every parameter (q, v, s and x paths included) gets one.
    for name, p in field.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    q.requires_grad_(True)
    x.requires_grad_(True)
    field(q, v, s, x).sum().backward()
    assert q.grad.abs().sum() > 0 and x.grad.abs().sum() > 0


def test_acceleration_field_rejects_bad_shapes_and_sizes():
    field = AccelerationField(action_dim=2, horizon=6, token_dim=5, hidden_dim=16)
    q, v, s, x = _field_inputs()
    with pytest.raises(ValueError, match="q and v must have shape"):
        field(q[:, :5], v[:, :5], s, x)
    with pytest.raises(ValueError, match="s must have shape"):
        field(q, v, s[:, None], x)
    with pytest.raises(ValueError, match="x must have shape"):
        field(q, v, s, x[:, :4])
    with pytest.raises(ValueError, match="hidden_dim must be >= 1"):
        AccelerationField(action_dim=2, horizon=6, token_dim=5, hidden_dim=0)

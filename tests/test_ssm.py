"""Tests for lerobot_chronos.ssm: SSD scan vs loop oracle, step vs forward, causality, ZOH."""

import math

import pytest
import torch

from lerobot_chronos import ssm
from lerobot_chronos.ssm import Mamba2Mixer, SelectiveSSM, SSMCache, sequential_scan, ssd_scan, zoh_input_weight


def _scan_inputs(b=2, l=23, h=3, p=4, n=5, dtype=torch.float64, dt_scale=0.3, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, l, h, p, generator=g, dtype=dtype)
    dt = torch.nn.functional.softplus(torch.randn(b, l, h, generator=g, dtype=dtype)) * dt_scale
    A = -torch.exp(torch.rand(h, generator=g, dtype=dtype) * 2.0)
    B = torch.randn(b, l, n, generator=g, dtype=dtype)
    C = torch.randn(b, l, n, generator=g, dtype=dtype)
    h0 = torch.randn(b, h, p, n, generator=g, dtype=dtype)
    return x, dt, A, B, C, h0


def _small_model(n_layers=2, d_model=16, d_conv=4, chunk_size=5, dtype=torch.float64, seed=0):
    torch.manual_seed(seed)
    model = SelectiveSSM(d_model, n_layers, d_state=8, expand=2, d_conv=d_conv, head_dim=8, chunk_size=chunk_size)
    return model.to(dtype)


# ssd_scan against the token-by-token oracle.


@pytest.mark.parametrize("l", [1, 7, 8, 16, 23, 50])
@pytest.mark.parametrize("with_initial_state", [False, True])
def test_ssd_scan_matches_sequential_scan(l, with_initial_state):
    x, dt, A, B, C, h0 = _scan_inputs(l=l)
    h0 = h0 if with_initial_state else None
    y_ref, state_ref = sequential_scan(x, dt, A, B, C, initial_state=h0)
    y, state = ssd_scan(x, dt, A, B, C, chunk_size=8, initial_state=h0)
    assert y.shape == x.shape and state.shape == (2, 3, 4, 5)
    torch.testing.assert_close(y, y_ref, rtol=0, atol=1e-10)
    torch.testing.assert_close(state, state_ref, rtol=0, atol=1e-10)


def test_ssd_scan_initial_state_matters():
    x, dt, A, B, C, h0 = _scan_inputs(l=9)
    y0, _ = ssd_scan(x, dt, A, B, C, chunk_size=4)
    y1, _ = ssd_scan(x, dt, A, B, C, chunk_size=4, initial_state=h0)
    assert (y1 - y0).abs().max() > 1e-3


def test_ssd_scan_splits_like_the_recurrence():
    """Scanning [0, L) equals scanning [0, m) and then [m, L) from the state at m."""
    x, dt, A, B, C, _ = _scan_inputs(l=30)
    y, state = ssd_scan(x, dt, A, B, C, chunk_size=7)
    m = 11
    y1, s1 = ssd_scan(x[:, :m], dt[:, :m], A, B[:, :m], C[:, :m], chunk_size=7)
    y2, s2 = ssd_scan(x[:, m:], dt[:, m:], A, B[:, m:], C[:, m:], chunk_size=7, initial_state=s1)
    torch.testing.assert_close(torch.cat([y1, y2], dim=1), y, rtol=0, atol=1e-10)
    torch.testing.assert_close(s2, state, rtol=0, atol=1e-10)


def test_ssd_scan_strong_decay_float32():
    """Delta A down to about -20 a step: a chunk's decay reaches exp(-400); no inf/nan, still equal."""
    x, dt, A, B, C, h0 = _scan_inputs(l=40, dtype=torch.float32, dt_scale=5.0)
    A = A * 4
    y_ref, s_ref = sequential_scan(x, dt, A, B, C, initial_state=h0)
    y, s = ssd_scan(x, dt, A, B, C, chunk_size=20, initial_state=h0)
    assert torch.isfinite(y).all() and torch.isfinite(s).all()
    torch.testing.assert_close(y, y_ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(s, s_ref, rtol=1e-5, atol=1e-5)


def test_ssd_scan_gradients_match_sequential_scan():
    inputs = _scan_inputs(b=1, l=13, h=2, p=2, n=3)
    grads = []
    for scan in (lambda *a: sequential_scan(*a[:5], initial_state=a[5]),
                 lambda *a: ssd_scan(*a[:5], chunk_size=4, initial_state=a[5])):
        leaves = [t.clone().requires_grad_(True) for t in inputs]
        y, state = scan(*leaves)
        (y.square().sum() + state.sum()).backward()
        grads.append([t.grad for t in leaves])
    for g_ref, g in zip(*grads):
        torch.testing.assert_close(g, g_ref, rtol=0, atol=1e-9)


def test_ssd_scan_rejects_bad_arguments():
    x, dt, A, B, C, _ = _scan_inputs(l=4)
    with pytest.raises(ValueError, match="chunk_size"):
        ssd_scan(x, dt, A, B, C, chunk_size=0)
    with pytest.raises(ValueError, match="backend"):
        ssd_scan(x, dt, A, B, C, chunk_size=2, backend="cuda")


# Zero-order hold (eq. ssm_discretization_revised) against closed forms.


def test_zoh_input_weight_boundary_values():
    A = torch.tensor([-0.5, -2.0, -8.0], dtype=torch.float64)
    small = torch.full((3,), 1e-7, dtype=torch.float64)
    torch.testing.assert_close(zoh_input_weight(small, A), small, rtol=1e-6, atol=0)
    large = torch.full((3,), 50.0, dtype=torch.float64)
    torch.testing.assert_close(zoh_input_weight(large, A), 1.0 / A.abs(), rtol=1e-9, atol=0)
    # The integral of eq. ssm_discretization_revised, by the trapezoid rule.
    r = torch.linspace(0.0, 0.7, 20001, dtype=torch.float64)
    integral = torch.trapezoid(torch.exp((0.7 - r)[:, None] * A), r, dim=0)
    torch.testing.assert_close(zoh_input_weight(torch.full((3,), 0.7, dtype=torch.float64), A), integral,
                               rtol=1e-7, atol=0)


@pytest.mark.parametrize("scan", ["ssd", "sequential"])
def test_zoh_constant_input_geometric_series(scan):
    """One head, p = n = 1, u = B = C = 1: h_t = w (1 - Abar^t) / (1 - Abar) = (1 - exp(t Delta A)) / |A|,
    the exact solution of dh/dtau = A h + 1 at tau = t Delta; Euler (w = Delta) would give h_1 = 0.5, not 0.316."""
    L, delta, a_rate = 9, 0.5, 2.0
    x = torch.ones(1, L, 1, 1, dtype=torch.float64)
    dt = torch.full((1, L, 1), delta, dtype=torch.float64)
    A = torch.tensor([-a_rate], dtype=torch.float64)
    B = C = torch.ones(1, L, 1, dtype=torch.float64)
    if scan == "ssd":
        y, state = ssd_scan(x, dt, A, B, C, chunk_size=4)
    else:
        y, state = sequential_scan(x, dt, A, B, C)
    t = torch.arange(1, L + 1, dtype=torch.float64)
    expected = (1.0 - torch.exp(-a_rate * delta * t)) / a_rate
    torch.testing.assert_close(y[0, :, 0, 0], expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(state.flatten(), expected[-1:], rtol=0, atol=1e-12)
    assert math.isclose(expected[0].item(), (1.0 - math.exp(-1.0)) / 2.0)


def test_zoh_is_independent_of_step_size_for_constant_input():
    """4 steps of Delta = 0.5 and 8 steps of Delta = 0.25 reach the same state (exact only under ZOH)."""
    A = torch.tensor([-1.5], dtype=torch.float64)
    states = []
    for L, delta in [(4, 0.5), (8, 0.25)]:
        x = torch.full((1, L, 1, 1), 0.8, dtype=torch.float64)
        dt = torch.full((1, L, 1), delta, dtype=torch.float64)
        B = torch.full((1, L, 1), 1.3, dtype=torch.float64)
        C = torch.ones(1, L, 1, dtype=torch.float64)
        states.append(ssd_scan(x, dt, A, B, C, chunk_size=3)[1])
    torch.testing.assert_close(states[0], states[1], rtol=0, atol=1e-12)


# Modules.


def test_bad_head_dim_raises():
    with pytest.raises(ValueError, match=r"2 \* 10 = 20 must be divisible by head_dim = 6"):
        Mamba2Mixer(d_model=10, d_state=4, expand=2, d_conv=4, head_dim=6, chunk_size=8)
    with pytest.raises(ValueError, match="head_dim"):
        SelectiveSSM(d_model=10, n_layers=1, d_state=4, expand=2, d_conv=4, head_dim=6, chunk_size=8)


def test_init_ranges():
    torch.manual_seed(0)
    mixer = Mamba2Mixer(d_model=64, d_state=4, expand=2, d_conv=4, head_dim=4, chunk_size=8)
    dt = torch.nn.functional.softplus(mixer.dt_bias)
    assert mixer.n_heads == 32
    assert dt.min() >= ssm.DT_MIN * (1 - 1e-5) and dt.max() <= ssm.DT_MAX * (1 + 1e-5)
    assert dt.max() / dt.min() > 10  # spread over the log range, not a constant
    minus_A = torch.exp(mixer.A_log)
    assert minus_A.min() >= 1.0 and minus_A.max() <= 16.0
    torch.testing.assert_close(mixer.D.detach(), torch.ones(32))


def test_dt_min_sets_the_slowest_initial_time_constant():
    """Delta log-uniform in [dt_min, DT_MAX]: time constants 1 / (Delta |A|) up to 1 / dt_min steps, reaching past
    an episode at dt_min = 1e-4 where Mamba's 1e-3 starts few heads there."""
    dt, tau = {}, {}
    for dt_min in (ssm.DT_MIN, 1e-4):
        torch.manual_seed(0)
        mixers = [b.mixer for b in SelectiveSSM(64, 4, 4, 2, 4, 4, 8, dt_min=dt_min).blocks]  # 128 heads
        dt[dt_min] = torch.cat([torch.nn.functional.softplus(m.dt_bias) for m in mixers]).detach()
        tau[dt_min] = 1 / (dt[dt_min] * torch.cat([torch.exp(m.A_log) for m in mixers]).detach())
    assert dt[1e-4].min() >= 1e-4 * (1 - 1e-5) and dt[1e-4].max() <= ssm.DT_MAX * (1 + 1e-5)
    assert dt[1e-4].min() < ssm.DT_MIN
    assert tau[1e-4].max() <= 1e4 and tau[ssm.DT_MIN].max() <= 1e3
    assert (tau[1e-4] > 300).float().mean() > 0.15 > 0.05 > (tau[ssm.DT_MIN] > 300).float().mean()
    with pytest.raises(ValueError, match=r"dt_min must lie in \(0, 0.1\), got 0.1"):
        Mamba2Mixer(d_model=8, d_state=4, expand=2, d_conv=4, head_dim=4, chunk_size=8, dt_min=0.1)


def test_alloc_shapes_and_zeros():
    model = _small_model(n_layers=3)
    caches = model.alloc(batch=2)
    assert len(caches) == 3
    for cache in caches:
        assert isinstance(cache, SSMCache)
        assert cache.conv_state.shape == (2, 16 * 2 + 2 * 8, 3)
        assert cache.ssm_state.shape == (2, 4, 8, 8)
        assert cache.ssm_state.dtype == torch.float64
        assert not cache.conv_state.any() and not cache.ssm_state.any()
    with pytest.raises(ValueError, match="expected 3 caches"):
        model.step(torch.zeros(2, 16, dtype=torch.float64), caches[:2])


@pytest.mark.parametrize("dtype,atol", [(torch.float64, 1e-10), (torch.float32, 1e-5)])
@pytest.mark.parametrize("d_conv", [1, 4])
def test_step_matches_forward(dtype, atol, d_conv):
    model = _small_model(d_conv=d_conv, dtype=dtype)
    x = torch.randn(2, 13, 16, dtype=dtype)
    with torch.no_grad():
        y_parallel = model(x)
        caches = model.alloc(batch=2)
        ys = []
        for t in range(x.shape[1]):
            before = [tuple(s.clone() for s in c) for c in caches]
            y_t, new_caches = model.step(x[:, t], caches)
            for c, b in zip(caches, before):  # functional: inputs are not mutated
                assert all(torch.equal(s, s0) for s, s0 in zip(c, b))
            caches = new_caches
            ys.append(y_t)
    torch.testing.assert_close(torch.stack(ys, dim=1), y_parallel, rtol=0, atol=atol)


def test_causality_jacobian():
    """dy_t/dx_tau = 0 exactly for tau > t, and != 0 for some tau < t (eq. causal_history_context).

    One layer with d_conv = 3: the conv sees 2 past tokens, so dy_{L-1}/dx_0 with L = 12 can only come
    through the recurrent state h_t."""
    model = _small_model(n_layers=1, d_conv=3, chunk_size=5)
    x = torch.randn(1, 12, 16, dtype=torch.float64)
    jac = torch.autograd.functional.jacobian(lambda inp: model(inp)[0], x)[:, :, 0]  # (t, d, tau, d)
    norms = jac.abs().sum(dim=(1, 3))  # (t, tau)
    L = x.shape[1]
    for t in range(L):
        assert torch.all(norms[t, t + 1:] == 0), f"y_{t} depends on future tokens"
        assert norms[t, t] > 0
        if t > 0:
            assert norms[t, :t].max() > 0, f"y_{t} carries no information from the past"
    assert norms[L - 1, 0] > 1e-8, "the first token does not reach the last step"


def test_gradient_reaches_first_token():
    """A loss at the last step sends gradient to x_0 through several chunks and both layers."""
    model = _small_model(n_layers=2, chunk_size=8, dtype=torch.float32)
    x = torch.randn(2, 40, 16, requires_grad=True)
    model(x)[:, -1].square().sum().backward()
    assert torch.isfinite(x.grad).all()
    assert x.grad[:, 0].abs().max() > 0
    assert all(p.grad is not None for p in model.parameters())


@pytest.mark.skipif(
    not (torch.cuda.is_available() and ssm._mamba_chunk_scan is not None), reason="needs CUDA and mamba_ssm"
)
def test_mamba_ssm_backend_matches_torch():
    inputs = _scan_inputs(b=2, l=77, h=4, p=16, n=32, dtype=torch.float32)
    x, dt, A, B, C, h0 = (t.cuda() for t in inputs)
    y_ref, s_ref = ssd_scan(x, dt, A, B, C, chunk_size=32, initial_state=h0, backend="torch")
    y, s = ssd_scan(x, dt, A, B, C, chunk_size=32, initial_state=h0, backend="mamba_ssm")
    torch.testing.assert_close(y, y_ref, rtol=1e-3, atol=1e-3)
    torch.testing.assert_close(s.float(), s_ref, rtol=1e-3, atol=1e-3)


def test_the_ssm_learns_to_carry_a_cue_across_a_hundred_identical_tokens():
    """Gradients through the whole sequence teach the read-out at the query what only the first tokens showed
    (benchmarks.ssm_recall at a smaller size): near chance at the start, exact after 200 steps."""
    from benchmarks.ssm_recall import recall_accuracy

    accuracy = recall_accuracy(gap=100, dt_min=ssm.DT_MIN, steps=200, d_model=64, n_layers=1)
    assert sum(accuracy[:20]) / 20 < 0.5 and sum(accuracy[-50:]) / 50 > 0.95

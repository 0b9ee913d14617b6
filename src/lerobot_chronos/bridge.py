"""Second-order action bridge: cubic clock, quartic noise schedule, target field, integrator.

Implements the Method section of the Chronos paper ("Physics-Informed Second-Order Action
Bridge" and "Causal Inference"): the bridge refines the IMLE coarse chunk q0 towards the expert
chunk q1 by integrating a learned acceleration field over bridge time s in [0, 1].

Glossary (code name -> paper symbol):
    s                   bridge time s in [0, 1], shape (B,); broadcast over the chunk
    q0, q1              coarse IMLE chunk q_0 and expert chunk q_1 = q_t*, shape (B, H, A)
    delta               q1 - q0, the OT displacement
    alpha, alpha_rate,  cubic Hermite clock alpha(s), its derivatives alpha_dot(s), alpha_ddot(s)
      alpha_accel
    q_ref, v_ref        reference path q_ref(s) and velocity v_ref(s)           (eq. cubic_ref)
    a_spline            nominal acceleration a_spline(s)                        (eq. cubic_vel_acc)
    sigma, sigma_rate   noise schedule sigma(s), sigma_dot(s): quartic          (eq. quartic_sigma)
                          or, as an ablation, first order                       (eq. first_order_sigma)
    sigma_max           sigma_max
    noise               epsilon ~ N(0, I), shape of the chunk                   (eq. noisy_bridge)
    q_s, v_s            noisy bridge state
    kp, kd              K_p, K_d of the target acceleration                      (eq. target_acc)
    x                   fused state token x_t, shape (B, token_dim)       (eq. anchored_acceleration)
    field               f_psi(q, v, s, x_t) with x_t bound, a callable (q, v, s) -> acceleration
    n_steps, ds         N integration steps, Delta s = 1 / N                   (alg. inference)
    grid                where in each step the field is evaluated: "exact_landing" (ours) or "left"
    H, A                chunk horizon H and action dimension d_a
"""

import math
from collections.abc import Callable
from typing import Literal

import torch
from torch import Tensor, nn

from lerobot_chronos.imle import FiLMResidualBlock


def _over_chunk(s: Tensor, like: Tensor) -> Tensor:
    """View s of shape (B,) as (B, 1, ..., 1) so that it broadcasts over a chunk shaped like `like`."""
    return s.reshape(s.shape + (1,) * (like.dim() - s.dim()))  # (B, 1, 1) for a (B, H, A) chunk


def _check_sigma_max(sigma_max: float) -> None:
    if not sigma_max >= 0.0:  # also rejects NaN
        raise ValueError(f"sigma_max must be >= 0, got {sigma_max!r}.")


# Cubic Hermite clock (eq. cubic_ref, cubic_vel_acc).


def cubic_clock(s: Tensor) -> Tensor:
    """alpha(s) = 3 s^2 - 2 s^3 (eq. cubic_ref).

    Boundary values: alpha(0) = 0, alpha(1/2) = 1/2, alpha(1) = 1.
    """
    return 3.0 * s**2 - 2.0 * s**3


def cubic_clock_rate(s: Tensor) -> Tensor:
    """alpha_dot(s) = 6 s (1 - s) (eq. cubic_vel_acc).

    Boundary values: alpha_dot(0) = alpha_dot(1) = 0, maximum alpha_dot(1/2) = 3/2.
    """
    return 6.0 * s * (1.0 - s)


def cubic_clock_accel(s: Tensor) -> Tensor:
    """alpha_ddot(s) = 6 - 12 s (eq. cubic_vel_acc).

    Boundary values: alpha_ddot(0) = 6, alpha_ddot(1/2) = 0, alpha_ddot(1) = -6.
    """
    return 6.0 - 12.0 * s


# Quartic bell noise schedule (eq. quartic_sigma, quartic_sigma_dot).


def quartic_sigma(s: Tensor, sigma_max: float) -> Tensor:
    """sigma(s) = 16 sigma_max s^2 (1 - s)^2 (eq. quartic_sigma).

    Boundary values: sigma(0) = sigma(1) = 0, maximum sigma(1/2) = sigma_max.
    Raises ValueError if sigma_max < 0.
    """
    _check_sigma_max(sigma_max)
    return 16.0 * sigma_max * s**2 * (1.0 - s) ** 2


def quartic_sigma_rate(s: Tensor, sigma_max: float) -> Tensor:
    """sigma_dot(s) = 32 sigma_max s (1 - s) (1 - 2 s) (eq. quartic_sigma_dot).

    Boundary values: sigma_dot(0) = sigma_dot(1/2) = sigma_dot(1) = 0 (eq. noise_boundary).
    Raises ValueError if sigma_max < 0.
    """
    _check_sigma_max(sigma_max)
    return 32.0 * sigma_max * s * (1.0 - s) * (1.0 - 2.0 * s)


# First-order noise schedule, an ablation (eq. first_order_sigma).


def first_order_sigma(s: Tensor, sigma_max: float) -> Tensor:
    """sigma(s) = 4 sigma_max s (1 - s) (eq. first_order_sigma): the paper's parabolic sigma_par, scaled so that it
    peaks at sigma_max like the quartic schedule. Its zeros at s = 0, 1 are of first order.

    Boundary values: sigma(0) = sigma(1) = 0, maximum sigma(1/2) = sigma_max.
    Raises ValueError if sigma_max < 0.
    """
    _check_sigma_max(sigma_max)
    return 4.0 * sigma_max * s * (1.0 - s)


def first_order_sigma_rate(s: Tensor, sigma_max: float) -> Tensor:
    """sigma_dot(s) = 4 sigma_max (1 - 2 s) (eq. first_order_sigma).

    Boundary values: sigma_dot(0) = 4 sigma_max, sigma_dot(1/2) = 0, sigma_dot(1) = -4 sigma_max: the velocity
    half of eq. noise_boundary does not hold.
    Raises ValueError if sigma_max < 0.
    """
    _check_sigma_max(sigma_max)
    return 4.0 * sigma_max * (1.0 - 2.0 * s)


# Schedule name (ChronosConfig.bridge_noise_schedule) -> (sigma, sigma_dot).
NOISE_SCHEDULES = {
    "quartic": (quartic_sigma, quartic_sigma_rate),
    "first_order": (first_order_sigma, first_order_sigma_rate),
}


# Reference bridge, noisy state and target acceleration.


def reference_bridge(q0: Tensor, q1: Tensor, s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(q_ref, v_ref, a_spline) of the cubic reference bridge (eq. cubic_ref, cubic_vel_acc).

    q_ref = q0 + alpha(s) delta, v_ref = alpha_dot(s) delta, a_spline = alpha_ddot(s) delta.
    Boundary values: (q0, 0, 6 delta) at s = 0, ((q0 + q1) / 2, 1.5 delta, 0) at s = 1/2 and
    (q1, 0, -6 delta) at s = 1. Shapes: q0, q1 (B, H, A), s (B,) -> three (B, H, A).
    """
    delta = q1 - q0  # (B, H, A)
    s = _over_chunk(s, delta)  # (B, 1, 1)
    q_ref = q0 + cubic_clock(s) * delta
    v_ref = cubic_clock_rate(s) * delta
    a_spline = cubic_clock_accel(s) * delta
    return q_ref, v_ref, a_spline


def noisy_bridge_state(
    q0: Tensor,
    q1: Tensor,
    s: Tensor,
    noise: Tensor,
    sigma_max: float,
    schedule: Literal["quartic", "first_order"] = "quartic",
) -> tuple[Tensor, Tensor]:
    """(q_s, v_s) = (q_ref + sigma(s) eps, v_ref + sigma_dot(s) eps) (eq. noisy_bridge).

    The same eps perturbs position and velocity. Boundary values with the quartic schedule: (q0, 0) at
    s = 0 and (q1, 0) at s = 1, whatever the noise (eq. noise_boundary). With the first-order schedule
    (eq. first_order_sigma) the positions are still q0 and q1 but the velocities are +-4 sigma_max eps.
    Shapes: q0, q1, noise (B, H, A), s (B,). Raises ValueError for an unknown schedule.
    """
    if schedule not in NOISE_SCHEDULES:
        raise ValueError(f"schedule must be one of {sorted(NOISE_SCHEDULES)}, got {schedule!r}.")
    sigma, sigma_rate = NOISE_SCHEDULES[schedule]
    q_ref, v_ref, _ = reference_bridge(q0, q1, s)
    s = _over_chunk(s, q_ref)  # (B, 1, 1)
    q_s = q_ref + sigma(s, sigma_max) * noise
    v_s = v_ref + sigma_rate(s, sigma_max) * noise
    return q_s, v_s


def target_acceleration(
    q: Tensor, v: Tensor, s: Tensor, q0: Tensor, q1: Tensor, kp: float, kd: float
) -> Tensor:
    """a_tar = a_spline(s) + K_p (q_ref(s) - q) + K_d (v_ref(s) - v) (eq. target_acc).

    On the reference path (q, v) = (q_ref(s), v_ref(s)) it equals a_spline(s): 6 delta at s = 0,
    0 at s = 1/2, -6 delta at s = 1. Shapes: q, v, q0, q1 (B, H, A), s (B,) -> (B, H, A).
    """
    q_ref, v_ref, a_spline = reference_bridge(q0, q1, s)
    return a_spline + kp * (q_ref - q) + kd * (v_ref - v)


# Inference: time grid and the integration loop (eq. symplectic_euler, alg. inference).


def _grid_offset(n_steps: int) -> float:
    """c_N = (3N + 2) / (6 (N + 1)): where inside each step the field is evaluated (see bridge_time_grid)."""
    return (3 * n_steps + 2) / (6 * (n_steps + 1))


def bridge_time_grid(
    n_steps: int, grid: Literal["exact_landing", "left"] = "exact_landing", device=None, dtype=None
) -> Tensor:
    """The N bridge times s_r = (r + c) / N, r = 0..N-1: c = c_N = (3N + 2) / (6 (N + 1)) for the
    ``"exact_landing"`` grid (ours), c = 0 for ``"left"`` endpoints (the reference code's, kept as an ablation).

    Deviation from the paper: alg. inference writes s_r without saying where in step r it lies.
    The RMBench reference code takes left endpoints s_r = r / N; with the exact spline field its
    symplectic Euler then lands at q0 + 1.68 delta for N = 5 (q0 + (1 + 1/N)(1 + 2/N) delta in
    general), i.e. it overshoots q1 by 68%.

    Derivation: for the spline field a(s) = (6 - 12 s) delta with v(0) = 0, symplectic Euler gives
    v^(r) = ds sum_{k<r} a(s_k) and q^(N) = q0 + ds^2 sum_{k<N} (N - k) a(s_k). On a uniform grid
    s_k = (k + c) / N this is exactly

        q^(N) = q0 + (N + 1)(N + 2 - 6 c) / N^2 * delta.

    c = 0 (left endpoints) gives the overshoot above; c = 1/2 (midpoints) integrates the velocity
    exactly (a is linear in s) but lands at q0 + (1 - 1/N^2) delta; c = c_N is the one uniform
    grid on which q^(N) = q1 exactly, at the same cost of one field evaluation per step and with
    the paper's update rule untouched. c_N = 1/2 - 1/(6 (N + 1)), so the grid is the midpoint
    grid moved earlier by less than Delta s / 36 for N >= 5: 5/12 for N = 1, 17/36 for N = 5;
    the price is a final velocity of 2 delta / (N (N + 1)) instead of 0, which is not returned.
    All s_r of the exact-landing grid lie in (0, 1), where the field is trained (s ~ U(0, 1)).

    Raises ValueError if n_steps < 1 or the grid is unknown.
    """
    if not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}.")
    offsets = {"exact_landing": _grid_offset(n_steps), "left": 0.0}
    if grid not in offsets:
        raise ValueError(f"grid must be one of {sorted(offsets)}, got {grid!r}.")
    r = torch.arange(n_steps, device=device, dtype=torch.float64)
    times = (r + offsets[grid]) / n_steps  # (N,)
    return times.to(dtype=dtype if dtype is not None else torch.get_default_dtype())


def integrate_bridge(
    field: Callable[[Tensor, Tensor, Tensor], Tensor],
    q0: Tensor,
    n_steps: int,
    grid: Literal["exact_landing", "left"] = "exact_landing",
) -> Tensor:
    """Integrate the acceleration field from (q0, v = 0) over s in [0, 1]; returns q^(N).

    Symplectic (semi-implicit) Euler, eq. symplectic_euler / alg. inference, with Delta s = 1/N:
        v^(r+1) = v^(r) + Delta s f(q^(r), v^(r), s_r)
        q^(r+1) = q^(r) + Delta s v^(r+1)
    with s_r from bridge_time_grid (see there why not left endpoints by default). With the analytic target
    field `lambda q, v, s: target_acceleration(q, v, s, q0, q1, kp, kd)` and kp = kd = 0 this
    lands on q1 exactly for every N. With PD terms active it does not: kp = kd = 4 leaves
    -2.4% of delta at N = 5, then +0.32%, +0.49%, +0.32%, +0.18% at N = 10, 20, 40, 80 (first
    order in 1/N, not monotone at small N). The cause is the K_d term: under kick-then-drift the
    position q^(r) is about half a step ahead of the velocity v^(r), so f sees a velocity that
    lags s_r by about Delta s / 2 and K_d (v_ref - v) is not zero on the reference path.
    Left endpoints with the same PD terms miss by +10.3% at N = 5.

    field(q, v, s): q, v (B, H, A), s (B,) -> (B, H, A); ``grid`` as in bridge_time_grid.
    Raises ValueError if n_steps < 1.
    """
    times = bridge_time_grid(n_steps, grid, device=q0.device, dtype=q0.dtype)  # (N,)
    ds = 1.0 / n_steps
    batch = q0.shape[0]
    q = q0
    v = torch.zeros_like(q0)  # v^(0) = 0 (eq. inference_init)
    for r in range(n_steps):
        s = times[r].expand(batch)  # (B,)
        a = field(q, v, s)  # (B, H, A)
        v = v + ds * a
        q = q + ds * v
    return q


# Learned acceleration field f_psi (eq. anchored_acceleration, pred_acc).


def sinusoidal_embedding(s: Tensor, dim: int) -> Tensor:
    """Sinusoidal features of bridge time, (B,) -> (B, dim); dim must be even.

    Frequencies are geometric from 1 to 1000 rad per unit s, so that s in [0, 1] is resolved from
    the whole bridge down to about 1/1000 of it. At s = 0 the output is [0, ..., 0, 1, ..., 1].
    """
    if dim % 2 != 0:
        raise ValueError(f"dim must be even, got {dim!r}.")
    half = dim // 2
    freqs = torch.exp(torch.linspace(0.0, math.log(1000.0), half, device=s.device, dtype=s.dtype))  # (half,)
    angles = s[:, None] * freqs[None, :]  # (B, half)
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)  # (B, dim)


class AccelerationField(nn.Module):
    """f_psi(q, v, s, x_t): predicted bridge acceleration (eq. anchored_acceleration, pred_acc).

    [q, v] flattened to R^{2D} (D = H d_a, eq. q_dim) and lifted to hidden_dim, two FiLM residual MLP
    blocks conditioned on emb(s) + adapter(x_t), and a zero-initialised output layer, so f_psi = 0 at
    initialisation. Sees the state token x_t only, not the SSM context y_t (as in the paper).
    """

    def __init__(self, action_dim: int, horizon: int, token_dim: int, hidden_dim: int):
        super().__init__()
        sizes = (("action_dim", action_dim), ("horizon", horizon), ("token_dim", token_dim), ("hidden_dim", hidden_dim))
        for name, value in sizes:
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value!r}.")
        self.action_dim = action_dim
        self.horizon = horizon
        self.token_dim = token_dim
        self.hidden_dim = hidden_dim

        chunk = horizon * action_dim
        self.lift = nn.Linear(2 * chunk, hidden_dim)
        self.time_mlp = nn.Sequential(nn.Linear(hidden_dim, hidden_dim), nn.Mish(), nn.Linear(hidden_dim, hidden_dim))
        self.adapter = nn.Sequential(nn.Linear(token_dim, hidden_dim), nn.Mish(), nn.Linear(hidden_dim, hidden_dim))
        self.blocks = nn.ModuleList([FiLMResidualBlock(hidden_dim, hidden_dim) for _ in range(2)])
        self.norm = nn.LayerNorm(hidden_dim)
        self.out = nn.Linear(hidden_dim, chunk)

        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, q: Tensor, v: Tensor, s: Tensor, x: Tensor) -> Tensor:
        """q, v (B, H, A), s (B,), x (B, token_dim) -> acceleration (B, H, A)."""
        batch = q.shape[0]
        if q.shape != (batch, self.horizon, self.action_dim) or v.shape != q.shape:
            raise ValueError(
                f"q and v must have shape (B, {self.horizon}, {self.action_dim}), "
                f"got {tuple(q.shape)} and {tuple(v.shape)}."
            )
        if s.shape != (batch,):
            raise ValueError(f"s must have shape ({batch},), got {tuple(s.shape)}.")
        if x.shape != (batch, self.token_dim):
            raise ValueError(f"x must have shape ({batch}, {self.token_dim}), got {tuple(x.shape)}.")

        cond = self.time_mlp(sinusoidal_embedding(s, self.hidden_dim)) + self.adapter(x)  # (B, hidden)
        h = self.lift(torch.cat([q.flatten(1), v.flatten(1)], dim=-1)) + cond  # (B, hidden)
        for block in self.blocks:
            h = block(h, cond)  # (B, hidden)
        return self.out(self.norm(h)).unflatten(1, (self.horizon, self.action_dim))  # (B, H, A)

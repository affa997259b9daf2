"""Python reference of the L1 fuzzy adaptive controller (docs/model.md section 2).

Test oracle for the C FMU (which must match it to 1e-9 V). Each formula is written in the
evaluation order of docs/model.md section 2, left to right, with plain float64 operations; dot products
and norms are summed sequentially in rule order j = 0..26, as a C loop does. (The C side
must not contract a*b + c into FMA: build with -ffp-contract=off.)

Variants (L1Params.variant, by value; the FMU's Enumeration parameter `variant`, whose items
VARIANT_NAMES names: the L1Variant type of fmu_src/L1FuzzyController/model.toml, which also says
which parameters each variant uses; tests/test_variant_parameters.py holds this reference and the
FMU to it):
  0  the law of docs/model.md section 2.4 exactly;
  1  0 plus the piecewise-constant adaptive law of Cao & Hovakimyan for sampled systems:
     sigma_hat = -Phi(Ts)^-1 exp(-alpha Ts) s_tilde, Phi(Ts) = (1 - exp(-alpha Ts))/alpha, added
     to eta in the exactly discretised predictor and in the filter, gain K_pc;
  2  1 with the second-order filter D(s) = (s + z_D)/s^2, u = K_pc (x1 + z_D x2), x1' = r,
     x2' = x1 (the integrators stop while u is clamped);
  3  2 with the sample-mean acceleration a + beta. beta is defined per communication step from the
     inputs at two consecutive communication points t_{k-1}, t_k: beta_k = (v_k - v_{k-1})/h_{k-1}
     - (a_{k-1} + a_k)/2, h_{k-1} = t_k - t_{k-1} the length of the step that just ended (the mean of
     a over that step minus the trapezoid of its two samples); beta = 0 at the first communication
     point. It is computed once per communication step (`do_step`), whatever the inputs, low-pass
     filtered (beta_k = e^{-w_beta h_{k-1}} beta_{k-1} + (1 - e^{-w_beta h_{k-1}}) beta_raw_k; w_beta = 0:
     unfiltered) and held over the h/Ts samples of the step; `update` is `do_step` with h = Ts.
     The default of L1Params, as of the FMU.
  4  3 with the estimates frozen at their start values (Gamma = 0), written as the linear law it
     reduces to (docs/model.md section 2.6): with q = exp(-alpha Ts) and m = theta_0 - Omega_0 u,
     r_k = (q/Phi)(s_k - q s_{k-1}) + (m_k - q m_{k-1}) (r_0 = m_0) into the filter of variant 2;
     no predictor, fuzzy basis, sigma_hat or adaptation (s_hat, s_tilde, eta, sigma_hat and phi
     stay 0, Omega_hat and theta_hat at their start values).
  5  gain-adaptive L1 law (docs/model.md section 2.7): variant 3's s, beta, fuzzy basis and
     piecewise-constant law, with
       - Omega_hat a real estimate of the input gain: starts at Omega_n and follows the normalised
         gradient law on second differences, with psi = (u_{k-1} - 2 u_{k-2}) + u_{k-3} and
         z_k = (s_k - q s_{k-1})/Phi, eps = -((z_k - 2 z_{k-1}) + z_{k-2}) - Omega_k psi,
         Omega_{k+1} = clamp(Omega_k + Ts Omega_rate eps psi/(psi_0^2 + psi^2), Omega_lo, Omega_hi),
         run only on samples whose inputs are fresh (the fourth and later of consecutive
         one-sample communication steps);
       - a probing square wave of amplitude A_probe and period N_probe samples added to u;
       - the filter input r_k = (eta_k + sigma_k) - q Omega_k u_{k-1} (the input effect of the last
         step, which sigma_k contains, taken out again: no internal -Omega u feedback), and the
         filter gain normalised by the estimate, K_k = K_pc Omega_n / Omega_{k+1}, inside the first
         integrator: x1+ = x1 + Ts (K_k r_k), x2+ = x2 + Ts x1, u_raw = x1+ + z_D x2+;
       - theta_hat by the gradient law of variants 0-3 with the gain Omega_rate theta_rate (0: frozen).

L1FuzzyController(params, options) takes the study's options (controller/l1_options.py: the
remedies and ablation switches of docs/tracking-study.md); their defaults are the law above.

Also here: the fast-adaptation-limit yardstick (a sampled PI on s) and the paper's
closed-loop reference system (eq. 29) in transfer-function form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from l1_pneumatic_cosim.controller.gain_estimator import DITHER_N_MAX, PA_PER_BAR, GainEstimator, GainEstimatorParams
from l1_pneumatic_cosim.controller.observer import Observer

from .fuzzy import N_RULES, fuzzy_basis
from .l1_options import L1Options, proj_ball, proj_scalar


#: the items of the FMU's L1Variant, by value (tests/test_variant_parameters.py: equal to model.toml's)
VARIANT_NAMES = ("paper_literal", "piecewise_constant", "second_order_filter", "sample_mean_acceleration", "linear",
                 "gain_adaptive", "bench_adaptive")

#: input names of L1FuzzyController.update / run, in argument order
L1_INPUTS = ("y_ref", "y_ref_d", "y_ref_dd", "y_ref_ddd", "y", "v", "a", "p_P", "p_N")


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _seq_dot(a, b) -> float:
    """sum_j a_j*b_j, accumulated in index order (same rounding as the C loop)."""
    acc = 0.0
    for x, y in zip(a.tolist(), b.tolist()):
        acc += x * y
    return acc


@dataclass
class L1Params(GainEstimatorParams):
    """Parameters of docs/model.md section 2 (SI units; centres of p_bar in bar). The defaults are
    the FMU's start values (fmu_src/L1FuzzyController/model.toml). Variant 6's estimator
    parameters (dither_A ... model_tau) are GainEstimatorParams', inherited under the FMU's names."""
    lam: float = 12.0         # lambda of s = e'' + 2 lambda e' + lambda^2 e
    alpha: float = 10.0       # predictor pole; also in d
    K: float = 65.0           # filter gain, C(s) = Omega K / (s + Omega K)
    Gamma: float = 1.0        # adaptation gain of the gradient laws of variants 0-3
    Omega_min: float = 0.01
    Omega_max: float = 20.0
    Omega_0: float = 0.01
    theta_max: float = 20.0
    theta_0: float = 0.0      # initial value of all 27 elements
    u_max: float = 10.0       # V
    Ts: float = 1e-3          # s
    c_u: tuple = (-2.0, 0.0, 2.0)
    w_u: float = 0.5
    c_p: tuple = (2.0, 4.0, 6.0)
    w_p: float = 0.5
    c_d: tuple = (-0.04, 0.0, 0.04)
    w_d: float = 0.01
    variant: int = 6          # as the FMU; 0 is the paper-literal law
    K_pc: float = 4.0         # filter gain of variants 1-6
    z_D: float = 20.0         # zero of D(s) = (s + z_D)/s^2 (variants 2-5)
    w_beta: float = 30.0      # variants 3-5: low-pass cut-off (rad/s) on beta; 0 = unfiltered
    Omega_n: float = 40.0     # variants 5, 6 and the bench observer: nominal input gain, start of Omega_hat; K = K_pc at Omega_hat = Omega_n
    Omega_lo: float = 2.8     # variant 5: projection bounds of Omega_hat
    Omega_hi: float = 280.0
    psi_0: float = 1e-3       # variant 5: V, regularisation of the normalised gradient
    A_probe: float = 5e-3     # variant 5: V, amplitude of the probing square wave (0: none)
    N_probe: int = 8          # variant 5: its period in samples (even, >= 2)
    theta_rate: float = 0.0   # variant 5: gain of the theta_hat law relative to Omega_rate (0: frozen)
    sensing: int = 1          # 0: v and a are inputs (exact states); 1: bench, estimated by the observer
    obs_w0: float = 100.0     # bench: observer bandwidth (rad/s), poles at exp(-obs_w0 Ts)
    obs_input: int = 0        # bench: 0 the command (q = Omega_n u - obs_k v - obs_c a), 1 the pressure force
    obs_k: float = 1262.0     # bench, obs_input 0: nominal pneumatic stiffness per unit mass (1/s^2)
    obs_c: float = 8.8        # bench, obs_input 0: nominal viscous damping per unit mass (1/s)
    S_n: float = 4.5e-3       # bench, obs_input 1: nominal piston area (m^2)
    M_n: float = 17.0         # bench, obs_input 1: nominal moving mass (kg)
    Omega_rate: float = 1.0   # variant 5: 1/s, rate of the normalised gradient law of Omega_hat (0: every estimate fixed)

    def __post_init__(self):
        if not (0.0 < self.Omega_min <= self.Omega_0 <= self.Omega_max):
            raise ValueError("need 0 < Omega_min <= Omega_0 <= Omega_max")
        if not abs(self.theta_0) <= self.theta_max:
            raise ValueError("need |theta_0| <= theta_max")
        if self.Ts <= 0.0 or self.u_max <= 0.0:
            raise ValueError("need Ts > 0 and u_max > 0")
        if self.w_beta < 0.0:
            raise ValueError("need w_beta >= 0")
        if self.variant not in range(len(VARIANT_NAMES)):
            raise ValueError(f"variant must be one of {', '.join(f'{i} ({n})' for i, n in enumerate(VARIANT_NAMES))}")
        if not (0.0 < self.Omega_lo <= self.Omega_n <= self.Omega_hi):
            raise ValueError("need 0 < Omega_lo <= Omega_n <= Omega_hi")
        if not (self.psi_0 > 0.0 and self.A_probe >= 0.0 and self.theta_rate >= 0.0 and self.Omega_rate >= 0.0):
            raise ValueError("need psi_0 > 0, A_probe >= 0, theta_rate >= 0 and Omega_rate >= 0")
        if not (isinstance(self.N_probe, int) and self.N_probe >= 2 and self.N_probe % 2 == 0):
            raise ValueError("N_probe must be an even integer >= 2")
        if self.sensing not in (0, 1) or self.obs_input not in (0, 1) or not self.obs_w0 > 0.0:
            raise ValueError("need sensing and obs_input in (0, 1) and obs_w0 > 0")
        if not (self.lockin_tau > 0.0 and self.vel_tau > 0.0 and self.model_tau > 0.0):
            raise ValueError("need lockin_tau, vel_tau and model_tau > 0")
        if not (self.hunt_lp > 0.0 and self.hunt_tau > 0.0 and self.hunt_rise > 0.0 and self.hunt_fall > 0.0):
            raise ValueError("need hunt_lp, hunt_tau, hunt_rise and hunt_fall > 0")
        if not (isinstance(self.dither_N, int) and 4 <= self.dither_N <= DITHER_N_MAX):
            raise ValueError(f"dither_N must be an integer in 4 .. {DITHER_N_MAX}")
        if self.vel_pressure not in (0, 1) or self.lockin_comb not in (0, 1):
            raise ValueError("need vel_pressure and lockin_comb in (0, 1)")
        if self.variant == 6 and self.sensing != 1:
            raise ValueError("variant 6 needs sensing = 1 (bench)")

    def gain_estimator_params(self) -> GainEstimatorParams:
        """Variant 6's estimator parameters (the fields of the same names)."""
        names = GainEstimatorParams.__dataclass_fields__
        return GainEstimatorParams(**{k: getattr(self, k) for k in names})

    def basis(self, p_u, p_bar, d) -> np.ndarray:
        return fuzzy_basis(p_u, p_bar, d, self.c_u, self.w_u, self.c_p, self.w_p,
                           self.c_d, self.w_d)


def sliding_variables(p: "L1Params", y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a) -> tuple[float, float]:
    """s and d of docs/model.md section 2.1 from the inputs at t_k (a: the acceleration used)."""
    lam, alpha = p.lam, p.alpha
    e = float(y_ref) - float(y)
    e1 = float(y_ref_d) - float(v)
    e2 = float(y_ref_dd) - float(a)
    s = e2 + 2.0 * lam * e1 + lam * lam * e
    d = float(y_ref_ddd) + 2.0 * lam * e2 + lam * lam * e1 + alpha * s
    return s, d


class L1FuzzyController:
    """Discrete L1 fuzzy adaptive law, one `update` per sample Ts.

    State: u (the output u_k; no direct feedthrough), s_hat, Omega_hat, theta_hat.
    Diagnostic attributes hold the values of the last update (inputs at sample k):
      s, d, s_tilde (= s_hat_k - s_k), eta, phi (27,), and the updated states
      s_hat (= s_hat_{k+1}, the prediction for the next sample), Omega_hat, theta_hat (27,),
      theta_norm (Euclidean norm of theta_hat).
    Before the first update: s = s_hat = s_tilde = d = eta = 0, Omega_hat = Omega_0,
    theta_hat = theta_0 everywhere, phi = 0, u = 0.
    `options` (L1Options, controller/l1_options.py) switch on a study remedy or switch a part off;
    variants 0-3 count in proj_active the law evaluations (n_laws in all) at which the clamp or the
    projection changed an update.
    """

    def __init__(self, params: L1Params | None = None, options: L1Options | None = None):
        self.params = params if params is not None else L1Params()
        self.options = options if options is not None else L1Options()
        self.options.check_variant(self.params.variant, self.params.sensing)
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.u = 0.0
        self.s = self.s_hat = self.s_tilde = self.d = self.eta = 0.0
        self.Omega_hat = float(p.Omega_n if p.variant in (5, 6) else p.Omega_0)
        self.theta_hat = np.full(N_RULES, float(p.theta_0))
        self.theta_norm = math.sqrt(_seq_dot(self.theta_hat, self.theta_hat))
        self.phi = np.zeros(N_RULES)
        self._first = True    # s_hat is initialised with s on the first sample
        self.sigma_hat = self.a_used = 0.0
        self._x1 = self._x2 = 0.0                    # variants 2-5: integrators of D(s)
        self._v_prev = self._a_prev = self.beta = 0.0    # variants 3-5
        self._h_prev = 0.0                           # variants 3-5: length of the previous step (0: none)
        self._s_prev = self._m_prev = 0.0            # variants 4, 5: s (and variant 4: theta_0 - Omega_0 u) of the last sample
        self._z1 = self._z2 = 0.0                    # variant 5: z of the last two samples
        self._u1 = self._u2 = self._u3 = 0.0         # variant 5: u of the last three samples
        self._n_fresh = 0                            # variant 5: consecutive one-sample steps (capped at 4)
        self._phase = 0                              # variant 5: phase of the probing square wave
        self.K_eff = 0.0                             # variant 5: the normalised filter gain of the last sample
        self.estimator = GainEstimator(p.gain_estimator_params())   # variant 6
        self.gain_hf = self.gain_vel = 0.0           # variant 6: the estimates after the last sample
        self.chatter, self.Omega_floor = 0.0, p.Omega_lo   # variant 6: the hunting detector after it
        self._fresh = False                          # variant 6: this step has one sample (fresh inputs)
        self.observer = Observer(p.obs_w0, p.Ts, 2 if p.obs_input == 1 else 3)   # bench sensing
        self.v_est = self.a_est = 0.0                # bench sensing: the estimates of the last sample
        self._s_lpf = 0.0                            # options.lpf: the filtered prediction error
        self.proj_active = self.n_laws = 0           # variants 0-3: law evaluations clamped / in all

    def update(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> float:
        """One sample of the law with the inputs at t_k (a communication step of length Ts);
        returns u_{k+1}."""
        return self.do_step(self.params.Ts, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)

    def do_step(self, h, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> float:
        """One communication step of length h = n Ts with the inputs at its start (the FMU's
        doStep): beta once (variants 3-5), then n samples with the inputs held; returns u after it."""
        p = self.params
        n = int(round(h / p.Ts))
        if p.sensing == 1:
            return self._do_step_bench(n, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, p_P, p_N)
        if 3 <= p.variant <= 5:
            v, a = float(v), float(a)
            raw = ((v - self._v_prev) / self._h_prev - (self._a_prev + a) / 2.0
                   if self._h_prev > 0.0 else 0.0)
            if p.w_beta > 0.0:                       # low-pass at w_beta, exact at h_{k-1}
                eb = math.exp(-p.w_beta * self._h_prev)
                raw = eb * self.beta + (1.0 - eb) * raw
            self.beta = raw
            self._v_prev, self._a_prev, self._h_prev = v, a, float(h)
            if self.options.beta:
                a = a + self.beta
        if p.variant == 5:                           # the gain law needs fresh inputs at every sample
            self._n_fresh = min(self._n_fresh + 1, 4) if n == 1 else 0
        self._fresh = n == 1                         # variant 6's estimates likewise
        for _ in range(n):
            self._law_sample(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)
        return self.u

    def _law_sample(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> None:
        """One sample of the selected variant's law with the velocity and acceleration it is given."""
        variant = self.params.variant
        if variant == 4:
            self._update_linear(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a)
        elif variant == 6:
            self._update6(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)
        elif variant == 5:
            self._update5(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)
        else:
            self._update_adaptive(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)

    def _observer_input(self, u, p_P, p_N) -> float:
        """The observer's known input over a sample (controller/observer.py)."""
        p, x = self.params, self.observer.x
        if p.obs_input == 1:
            return p.S_n * (float(p_P) - float(p_N)) / p.M_n
        gain = self.Omega_hat if p.variant == 6 else p.Omega_n    # variant 6: its model gain
        return gain * u - p.obs_k * x[1] - p.obs_c * x[2]

    def _do_step_bench(self, n, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, p_P, p_N) -> float:
        """Bench sensing: the observer takes y once per communication step (the fresh sample);
        each sample runs the law on its v and a estimates, then predicts with the held u."""
        p, obs = self.params, self.observer
        if p.variant == 5:
            self._n_fresh = min(self._n_fresh + 1, 4) if n == 1 else 0
        self._fresh = n == 1
        obs.correct(y)
        for _ in range(n):
            v = float(obs.x[1])
            a = float(obs.x[2]) + (self._observer_input(self.u, p_P, p_N) if p.obs_input == 1 else 0.0)
            self.v_est, self.a_est, u_held = v, a, self.u
            self._law_sample(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N)
            obs.predict(self._observer_input(u_held, p_P, p_N))
        return self.u

    def _sliding(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a):
        return sliding_variables(self.params, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a)

    def _gradient_laws(self, dt, s_tilde, phi, u):
        """The fuzzy gradient laws of variants 0-3 over dt (semi-implicit: they come first in a
        sample), clamped to their bounds or projected (options.projection), driven by s_tilde or its
        low-pass (options.lpf); returns Omega_hat and theta_hat after them and stores them."""
        p, o = self.params, self.options
        G = p.Gamma
        sg = s_tilde
        if o.lpf > 0.0:
            ef = math.exp(-o.lpf * dt)
            self._s_lpf = ef * self._s_lpf + (1.0 - ef) * s_tilde
            sg = self._s_lpf
        if o.projection == "clamp":
            raw_O = self.Omega_hat + dt * G * sg * u
            Omega = _clamp(raw_O, p.Omega_min, p.Omega_max)
            raw_t = self.theta_hat - dt * G * sg * phi
            theta = np.minimum(np.maximum(raw_t, -p.theta_max), p.theta_max)
            active = Omega != raw_O or bool(np.any(theta != raw_t))
        else:
            yO = proj_scalar(self.Omega_hat, sg * u, p.Omega_min, p.Omega_max, o.eps)
            Omega = _clamp(self.Omega_hat + dt * G * yO, p.Omega_min, p.Omega_max)
            y = -sg * phi
            if o.projection == "smooth":
                yp = np.array([proj_scalar(th, yj, -p.theta_max, p.theta_max, o.eps)
                               for th, yj in zip(self.theta_hat.tolist(), y.tolist())])
                theta = np.minimum(np.maximum(self.theta_hat + dt * G * yp, -p.theta_max), p.theta_max)
            else:
                yp = proj_ball(self.theta_hat, y, p.theta_max, o.eps)
                theta = self.theta_hat + dt * G * yp
                nrm = math.sqrt(float(theta @ theta))
                if nrm > p.theta_max:
                    theta = theta * (p.theta_max / nrm)
            active = yO != sg * u or bool(np.any(yp != y))
        self.Omega_hat, self.theta_hat = Omega, theta
        self.n_laws += 1
        self.proj_active += bool(active)
        return Omega, theta

    def _store(self, s, d, phi, s_tilde, Omega_hat, theta_hat, eta, s_hat, u_next, a, sigma=0.0) -> float:
        self.s, self.d, self.s_tilde, self.eta, self.phi = s, d, s_tilde, eta, phi
        self.Omega_hat, self.theta_hat, self.s_hat = Omega_hat, theta_hat, s_hat
        self.theta_norm = math.sqrt(_seq_dot(theta_hat, theta_hat))
        self.sigma_hat, self.a_used = sigma, float(a)
        self.u = u_next
        return u_next

    def _update_adaptive(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> float:
        """Variants 0-3 (module docstring), one sample, in the evaluation order of the C FMU
        (variant 3: a is already a + beta): s, d and the fuzzy basis from the inputs at t_k and u_k,
        the gradient laws, then variant 0's Euler predictor and filter (the state clamp of u is both
        the projection and the anti-windup), or variants 1-3's exactly discretised predictor with the
        piecewise-constant law and their filter. options.n_sub > 1 repeats the inner part n_sub
        times at Ts/n_sub with u held."""
        p, o, u = self.params, self.options, self.u
        s, d = self._sliding(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a)
        p_bar = (float(p_P) + float(p_N)) / 2.0 / PA_PER_BAR
        phi = p.basis(u, p_bar, d)                   # p built from u_k
        if self._first:
            self.s_hat = s
            self._first = False
        dt = p.Ts / o.n_sub
        ea, Phi = self._predictor_coefficients(dt)
        filter2 = p.variant >= 2 and o.filter2
        x1, x2, du, sigma = self._x1, self._x2, 0.0, 0.0
        for _ in range(o.n_sub):
            s_tilde = self.s_hat - s
            Omega_hat, theta_hat = self._gradient_laws(dt, s_tilde, phi, u)
            eta = _seq_dot(phi, theta_hat)
            if p.variant == 0:
                self.s_hat = self.s_hat + dt * (-p.alpha * self.s_hat - Omega_hat * u + eta)
                du = du + dt * p.K * (eta - Omega_hat * u)
                continue
            sigma = -(ea / Phi) * s_tilde if o.pc else 0.0    # piecewise-constant adaptive law
            r = (eta + sigma) - Omega_hat * u
            self.s_hat = ea * self.s_hat + Phi * r
            if filter2:                              # D(s) = (s + z_D)/s^2 by forward Euler
                x1, x2 = x1 + dt * r, x2 + dt * x1
            else:
                du = du + dt * p.K_pc * r
        u_next = _clamp(self._integrators(x1, x2, p.K_pc) if filter2 else u + du, -p.u_max, p.u_max)
        return self._store(s, d, phi, s_tilde, Omega_hat, theta_hat, eta, self.s_hat, u_next, a, sigma)

    def _predictor_coefficients(self, dt=None):
        """exp(-alpha dt) and Phi = (1 - exp(-alpha dt))/alpha (dt for alpha = 0); dt = Ts by default."""
        alpha, dt = self.params.alpha, self.params.Ts if dt is None else dt
        ea = math.exp(-alpha * dt)
        return ea, ((1.0 - ea) / alpha if alpha > 0.0 else dt)

    def _filter2(self, r) -> float:
        """Variants 2-4: u_{k+1} = K_pc (x1 + z_D x2), clamped to u_max."""
        p = self.params
        return _clamp(self._filter2_raw(r, p.K_pc), -p.u_max, p.u_max)

    def _filter2_raw(self, r, gain) -> float:
        """One sample of D(s) = (s + z_D)/s^2 (variants 2-6): x1' = r, x2' = x1 by forward Euler;
        returns the unclamped gain (x1 + z_D x2) after it (_integrators)."""
        Ts = self.params.Ts
        return self._integrators(self._x1 + Ts * r, self._x2 + Ts * self._x1, gain)

    def _integrators(self, x1, x2, gain) -> float:
        """gain (x1 + z_D x2) from the integrators after a sample, which are kept only while that
        output is within u_max (anti-windup: they stop while u is clamped)."""
        p = self.params
        raw = gain * (x1 + p.z_D * x2)
        if abs(raw) <= p.u_max:
            self._x1, self._x2 = x1, x2
        return raw

    def _update_linear(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a) -> float:
        """Variant 4 (module docstring), one sample (a is already a + beta). The diagnostics of the
        predictor, the basis and the estimates keep their values of `reset`."""
        p = self.params
        ea, Phi = self._predictor_coefficients()
        s, d = self._sliding(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a)
        m = p.theta_0 - p.Omega_0 * self.u
        r = m if self._first else (ea / Phi) * (s - ea * self._s_prev) + (m - ea * self._m_prev)
        self._first = False
        self._s_prev, self._m_prev = s, m
        self.u = self._filter2(r)
        self.s, self.d, self.a_used = s, d, float(a)
        return self.u

    def _update6(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> float:
        """Variant 6 (docs/model.md section 2.9), one sample: variant 4's law, a sine dither on u, and
        on a fresh sample the gain estimator, whose model gain the bench observer uses."""
        p, est, u = self.params, self.estimator, self.u
        ea, Phi = self._predictor_coefficients()
        s, d = self._sliding(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a)
        m = p.theta_0 - p.Omega_0 * u
        r = m if self._first else (ea / Phi) * (s - ea * self._s_prev) + (m - ea * self._m_prev)
        raw = self._filter2_raw(r, p.K_pc)
        phasor = est.phasor()
        if self._fresh:
            self.Omega_hat = est.update(float(y), float(y_ref), u, phasor, float(p_P) - float(p_N), raw)
        self.u = _clamp(raw + est.dither(), -p.u_max, p.u_max)
        self._first = False
        self._s_prev, self._m_prev = s, m
        self.s, self.d, self.a_used = s, d, float(a)
        self.gain_hf, self.gain_vel = est.gain_hf, est.gain_vel
        self.chatter, self.Omega_floor = est.chatter, est.floor
        return self.u

    def _update5(self, y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a, p_P, p_N) -> float:
        """Variant 5 (module docstring, docs/model.md section 2.7), one sample (a is already a + beta),
        in the evaluation order of the C FMU."""
        p, u = self.params, self.u
        Ts, G = p.Ts, p.Omega_rate
        ea, Phi = self._predictor_coefficients()
        s, d = self._sliding(y_ref, y_ref_d, y_ref_dd, y_ref_ddd, y, v, a)
        p_bar = (float(p_P) + float(p_N)) / 2.0 / PA_PER_BAR
        phi = p.basis(u, p_bar, d)
        if self._first:
            self.s_hat = s
            self._first = False
        s_tilde = self.s_hat - s
        z = (s - ea * self._s_prev) / Phi            # the sampled s' + alpha s over the last step
        Omega_k = self.Omega_hat                     # the estimate of the last prediction
        Omega = Omega_k
        if self._n_fresh >= 4:
            psi = (self._u1 - 2.0 * self._u2) + self._u3
            eps = -((z - 2.0 * self._z1) + self._z2) - Omega_k * psi
            Omega = _clamp(Omega_k + Ts * G * eps * psi / (p.psi_0 * p.psi_0 + psi * psi), p.Omega_lo, p.Omega_hi)
        gain = Ts * G * p.theta_rate * s_tilde
        theta_hat = np.minimum(np.maximum(self.theta_hat - gain * phi, -p.theta_max), p.theta_max)
        eta = _seq_dot(phi, theta_hat)
        o = self.options
        sigma = -(ea / Phi) * s_tilde if o.pc else 0.0
        r = (eta + sigma) - (ea * Omega_k * self._u1 if o.leakfree else Omega * u)
        K = p.K_pc * p.Omega_n / Omega if o.normalise else p.K_pc
        raw = self._filter2_raw(K * r, 1.0)           # the gain K inside the first integrator
        self._phase = (self._phase + 1) % p.N_probe
        w = p.A_probe if self._phase < p.N_probe // 2 else -p.A_probe
        u_next = _clamp(raw + w, -p.u_max, p.u_max)
        s_hat = ea * self.s_hat + Phi * ((eta + sigma) - Omega * u)
        self._z2, self._z1, self._s_prev = self._z1, z, s
        self._u3, self._u2, self._u1 = self._u2, self._u1, u
        self.K_eff = K
        return self._store(s, d, phi, s_tilde, Omega, theta_hat, eta, s_hat, u_next, a, sigma)

    def run(self, inputs: dict, reset: bool = True) -> dict:
        """Feed a recorded input sequence (keys L1_INPUTS, equal-length 1-D arrays).

        Returns arrays of length N, index k = sample k:
          u          output at sample k = state u_k *before* update k (what the FMU
                     shows at t_k); u_next[k] = u_{k+1} = u[k+1]
          s, d, s_tilde, eta, s_hat, Omega_hat, theta_norm, sigma_hat, a_used, beta, K_eff   after update k
          gain_hf, gain_vel, chatter, Omega_floor              variant 6, after update k
          theta_hat, phi                                     (N, 27), after update k
        With reset=True (default) the controller is reset first.
        """
        if reset:
            self.reset()
        cols = [np.asarray(inputs[name], dtype=float) for name in L1_INPUTS]
        n = len(cols[0])
        if any(c.shape != (n,) for c in cols):
            raise ValueError("inputs must be 1-D arrays of equal length")
        scalars = ("u", "u_next", "s", "d", "s_tilde", "eta", "s_hat", "Omega_hat",
                   "theta_norm", "sigma_hat", "a_used", "beta", "K_eff", "gain_hf", "gain_vel", "chatter",
                   "Omega_floor")
        out = {k: np.empty(n) for k in scalars}
        out["theta_hat"] = np.empty((n, N_RULES))
        out["phi"] = np.empty((n, N_RULES))
        for k, row in enumerate(zip(*(c.tolist() for c in cols))):
            out["u"][k] = self.u
            out["u_next"][k] = self.update(*row)
            for name in scalars[2:]:
                out[name][k] = getattr(self, name)
            out["theta_hat"][k] = self.theta_hat
            out["phi"][k] = self.phi
        return out


class SPIController:
    """Fast-adaptation-limit yardstick of docs/model.md section 2: u = K*(s + alpha*integral(s)).

    The predictor and the filter of the L1 law share eta - Omega_hat*u, so (unclamped)
        u_{k+1} - u_k = K*(s_hat_{k+1} - s_hat_k) + K*alpha*Ts*s_hat_k.
    With s_hat replaced by the measured s this is the PI on s in velocity form:
        u_{k+1} = clamp(u_k + K*(s_k - s_{k-1}) + K*alpha*Ts*s_k, -u_max, u_max)
    i.e. u_{k+1} = K*(s_k - s_0 + alpha*I_{k+1}) with the forward-Euler integral
    I_{k+1} = I_k + Ts*s_k, as long as u is not clamped. Choices, made to mirror the L1 law:
      - u is the state (output u_k, no direct feedthrough; update returns u_{k+1});
      - s_{-1} = s_0 (like s_hat = s on the first sample), so u starts at 0 without a kick;
      - clamping the state u is the anti-windup (as in the L1 law).
    s is computed exactly as in L1FuzzyController (lam; alpha is used only in the integral).
    """

    def __init__(self, K: float = 30.0, alpha: float = 10.0, lam: float = 2.5,
                 u_max: float = 10.0, Ts: float = 1e-3):
        self.K, self.alpha, self.lam, self.u_max, self.Ts = K, alpha, lam, u_max, Ts
        self.reset()

    def reset(self) -> None:
        self.u = 0.0
        self.s = 0.0
        self._s_prev = None

    def update(self, y_ref, y_ref_d, y_ref_dd, y, v, a) -> float:
        """One sample with the inputs at t_k; returns u_{k+1}."""
        lam = self.lam
        e = float(y_ref) - float(y)
        e1 = float(y_ref_d) - float(v)
        e2 = float(y_ref_dd) - float(a)
        s = e2 + 2.0 * lam * e1 + lam * lam * e
        s_prev = s if self._s_prev is None else self._s_prev
        du = self.K * (s - s_prev) + self.K * self.alpha * self.Ts * s
        self.u = _clamp(self.u + du, -self.u_max, self.u_max)
        self.s, self._s_prev = s, s
        return self.u

    def run(self, inputs: dict, reset: bool = True) -> dict:
        """Like L1FuzzyController.run (same input keys; y_ref_ddd, p_P, p_N are unused).

        Returns {"u": u_k before update k, "u_next": u_{k+1}, "s": s_k}.
        """
        if reset:
            self.reset()
        names = ("y_ref", "y_ref_d", "y_ref_dd", "y", "v", "a")
        cols = [np.asarray(inputs[name], dtype=float).tolist() for name in names]
        out = {"u": [], "u_next": [], "s": []}
        for row in zip(*cols):
            out["u"].append(self.u)
            out["u_next"].append(self.update(*row))
            out["s"].append(self.s)
        return {k: np.array(v) for k, v in out.items()}


def reference_system(Omega: float, K: float = 65.0, alpha: float = 10.0) -> dict:
    """Transfer functions of the paper's closed-loop reference system (eq. 29), D(s) = 1/s.

    s_ref = H(s)*(-Omega*u_ref + h_ref + eps),  u_ref = C(s)/Omega * h_ref, hence (eq. 31)
        s_ref = G(s) h_ref + H(s) eps + s_in,  G = H (1 - C):
      C(s) = Omega K / (s + Omega K)   (eq. 27)
      H(s) = 1 / (s + alpha)
      G(s) = s / ((s + alpha)(s + Omega K))
    h_ref is the lumped uncertainty phi^T theta* (with F Lipschitz in s with constant L,
    eq. 14); the reference system is bounded if ||G||_L1 * L < 1 (eq. 28).
    Returns {"C", "H", "G": (num, den) polynomial coefficients, highest power first,
    "G_L1": ||G||_L1, "L_max": 1/||G||_L1 (the largest L allowed by eq. 28)}.
    """
    b = Omega * K
    g_l1 = g_l1_norm(Omega, K, alpha)
    return {
        "C": ([b], [1.0, b]),
        "H": ([1.0], [1.0, alpha]),
        "G": ([1.0, 0.0], [1.0, alpha + b, alpha * b]),
        "G_L1": g_l1,
        "L_max": 1.0 / g_l1,
    }


def g_l1_norm(Omega: float, K: float = 65.0, alpha: float = 10.0) -> float:
    """||G||_L1 = integral_0^inf |g(t)| dt for G(s) = s/((s+a)(s+b)), a = alpha, b = Omega K.

    g(t) = (b e^{-bt} - a e^{-at})/(b - a) starts at g(0) = 1, changes sign once at
    t* = ln(b/a)/(b - a) and integrates to G(0) = 0, so ||G||_L1 = 2*int_0^t* g
    = 2*(e^{-a t*} - e^{-b t*})/(b - a); for a = b it is 2/(e a).
    """
    a, b = float(alpha), float(Omega * K)
    if a <= 0.0 or b <= 0.0:
        raise ValueError("need alpha > 0 and Omega*K > 0")
    if math.isclose(a, b, rel_tol=1e-9):
        return 2.0 / (math.e * a)
    t_star = math.log(b / a) / (b - a)
    return 2.0 * (math.exp(-a * t_star) - math.exp(-b * t_star)) / (b - a)

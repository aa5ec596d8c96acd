"""An independent reference of the pump start-up model's continuous equations
(envs/fmus/PumpStartUp/readme.md): the right-hand sides written out again in numpy and
integrated with scipy's stiff Radau solver at tight tolerances, for stretches of an
episode without discrete events (no latch changes inside), so that the C model's
splitting scheme, substeps and closed-form water column can be checked against the ODEs themselves."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

# the design values of envs/fmus/PumpStartUp/readme.md (c_0 refined to 0.40, see model.c)
RHO, G, R, T, P_ATM = 998.0, 9.81, 287.05, 293.15, 1.013e5
W_MAX, A_DT, V_0, Z_TW = 0.50, 0.070, 0.010, 1.50
V_V, P_V0, C, B, TAU_V = 0.020, 6.0e5, 1.95e-9, 0.35, 0.3
K_L, W_ESC, TAU_ESC, RHO_0 = 2.5e-8, 0.14, 1.0, 1.185
W_BO = 0.79 * W_MAX
OMEGA_S = 2 * math.pi * 1500 / 60
J, T_SFC, T_RAMP, K_OMEGA = 6.0, 60.0, 30.0, 20.0
P_R = RHO * G * 0.090 * 30.0 / 0.88
C_0, C_AIR, T_F0, C_F, OMEGA_F = 0.40, 0.10, 1.0, 0.01, 0.1
H_SH, K_P, K_GV_R, A_R, V_GV = 39.0, 556.0, 556.0, 0.012, 0.001
A_P, L, H_ST, K_F, Q_R = 0.0314, 30.0, 27.5, 185.0, 0.090
ZETA_OPEN = 0.1


def fill(w):
    return min(1.0, max(0.0, (w - W_BO) / (W_MAX - W_BO)))


def inflow(y, m_v, w):
    p_c = P_ATM + RHO * G * (Z_TW - w)
    p_v = m_v * R * T / V_V
    r = p_c / p_v
    psi = 1.0 if r <= B else (0.0 if r >= 1 else math.sqrt(1 - ((r - B) / (1 - B)) ** 2))
    return y * C * RHO_0 * p_v * psi


def level_rate(w, m_in):
    p_c = P_ATM + RHO * G * (Z_TW - w)
    V_c = V_0 + A_DT * (W_MAX - w)
    m_out = K_L * (p_c - P_ATM) + p_c / (R * T) * A_DT * max(0.0, W_ESC - w) / TAU_ESC
    return -R * T * (m_in - m_out) / (RHO * G * V_c + p_c * A_DT)


def load_torque(omega, phi, Q):
    nu = omega / OMEGA_S
    t_air = C_AIR * C_0 * P_R / OMEGA_S * nu**2
    t_w = P_R / OMEGA_S * (C_0 * nu**2 + (1 - C_0) * abs(Q) / Q_R * nu)
    return t_air + phi * (t_w - t_air) + T_F0 * math.tanh(omega / OMEGA_F) + C_F * omega


@dataclass
class BlowOutSpinUp:
    """Air valve open until t_air_close, speed switch on from t_on (flow zero): states
    w, vessel air, air blown in, speed, air valve stroke."""

    t_on: float
    t_air_close: float

    def rates(self, t, x):
        w, m_v, _, omega, y = x
        u = 1.0 if t < self.t_air_close else 0.0
        m_in = inflow(y, m_v, w)
        dw = level_rate(w, m_in)
        if w >= W_MAX and dw > 0:
            dw = 0.0
        t_h = load_torque(omega, fill(w), 0.0)
        if t >= self.t_on:
            ref = min(OMEGA_S, OMEGA_S * (t - self.t_on) / T_RAMP)
            ff = J * OMEGA_S / T_RAMP if ref < OMEGA_S else 0.0
            t_m = min(T_SFC, max(0.0, t_h + ff + K_OMEGA * (ref - omega)))
        else:
            t_m = 0.0
        return [dw, -m_in, m_in, (t_m - t_h) / J, (u - y) / TAU_V]

    def solve(self, t_end, times):
        m_v0 = P_V0 * V_V / (R * T)
        breaks = sorted({0.0, self.t_on, self.t_air_close, t_end})
        x = np.array([W_MAX, m_v0, 0.0, 0.0, 0.0])
        out = []
        for a, b in zip(breaks[:-1], breaks[1:]):
            sel = [t for t in times if a < t <= b]
            sol = solve_ivp(
                self.rates,
                (a, b),
                x,
                method="Radau",
                rtol=1e-9,
                atol=1e-12,
                t_eval=sel + ([b] if not sel or sel[-1] != b else []),
                max_step=0.5,
            )
            for t, col in zip(sol.t, sol.y.T):
                if t in sel:
                    out.append(col.copy())
            x = sol.y[:, -1]
        return np.array(out)


def guide_vane_opening_flow(a0, Q0, t_open, times, omega=OMEGA_S, phi=1.0):
    """Flow in the pipe from flow Q0 at guide vane opening a0 > 0 (the loss is singular at
    a = 0), the vanes opening at v_gv for t_open seconds, then held; ball valve open, unit
    synchronized, runner watered. ``times`` count from that start."""
    k_bv = ZETA_OPEN / (2 * G * A_P**2)
    nu = omega / OMEGA_S

    def rate(t, x):
        a = a0 + V_GV * min(t, t_open)
        k = K_P + K_GV_R * (A_R / a) ** 2 + K_F + k_bv
        return [G * A_P / L * (phi * H_SH * nu * abs(nu) - H_ST - k * x[0] * abs(x[0]))]

    sol = solve_ivp(rate, (0.0, max(times)), [Q0], method="Radau", rtol=1e-10, atol=1e-13, t_eval=times, max_step=0.05)
    return sol.y[0]

"""An independent reference for the blow-out FMU: the equations of envs/fmus/BlowOut/readme.md
integrated with scipy's solve_ivp at tight tolerance, one interval per action."""

import numpy as np
from scipy.integrate import solve_ivp

DEFAULTS = dict(
    rho_water=998.0,
    g=9.81,
    R_air=287.05,
    T_air=293.15,
    T_ref=293.15,
    rho_ref=1.185,
    p_atm=1.013e5,
    w_max=0.5,
    A_dt=0.070,
    V_0=0.010,
    z_tw=1.5,
    V_vessel=0.020,
    p_vessel_0=6.0e5,
    C_valve=1.95e-9,
    b_valve=0.35,
    tau_valve=0.3,
    k_leak=2.5e-8,
    w_esc=0.14,
    tau_esc=1.0,
    w_start=0.5,
)


def simulate(actions, step_size=1.0, **overrides):
    """Water level [m] and air blown in [kg] after each step of ``actions`` (0/1)."""
    p = {**DEFAULTS, **overrides}
    RT = p["R_air"] * p["T_air"]

    def psi(r):
        b = p["b_valve"]
        if r <= b:
            return 1.0
        if r >= 1.0:
            return 0.0
        return np.sqrt(1.0 - ((r - b) / (1.0 - b)) ** 2)

    def rhs(t, x, u):
        w, y, m_vessel, _ = x
        p_c = p["p_atm"] + p["rho_water"] * p["g"] * (p["z_tw"] - w)
        V_c = p["V_0"] + p["A_dt"] * (p["w_max"] - w)
        p_v = m_vessel * RT / p["V_vessel"]
        m_in = y * p["C_valve"] * p["rho_ref"] * p_v * np.sqrt(p["T_ref"] / p["T_air"]) * psi(p_c / p_v)
        m_leak = p["k_leak"] * (p_c - p["p_atm"])
        m_esc = p_c / RT * p["A_dt"] * max(0.0, p["w_esc"] - w) / p["tau_esc"]
        dw = -RT * (m_in - m_leak - m_esc) / (p["rho_water"] * p["g"] * V_c + p_c * p["A_dt"])
        if w >= p["w_max"] and dw > 0:
            dw = 0.0
        return [dw, (u - y) / p["tau_valve"], -m_in, m_in]

    x = [p["w_start"], 0.0, p["p_vessel_0"] * p["V_vessel"] / RT, 0.0]
    levels, air = [], []
    for k, u in enumerate(actions):
        sol = solve_ivp(
            rhs,
            (k * step_size, (k + 1) * step_size),
            x,
            args=(float(u),),
            method="DOP853",
            rtol=1e-11,
            atol=1e-14,
            max_step=0.05,
        )
        x = sol.y[:, -1]
        x[0] = min(x[0], p["w_max"])
        levels.append(x[0])
        air.append(x[3])
    return np.array(levels), np.array(air)

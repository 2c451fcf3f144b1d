"""Reward (paper §III-E, constants from the authors' code; docs/benchmark.md, "Reward").

Potential Φ = −2.5·|v − 5| − 10·|t| − 1.0·|φ|·I{lane} + (I{lane} ? 1 + d : −(1 − d)), with t the lateral
offset from the target-lane centre (m), φ the heading (rad), d the ego vector's deadend distance
(∈ [0, 1]) and I{lane} whether the ego's centre is in the target lane.

- ``potential`` (default, authors' code): r = Φ_t − Φ_{t−1} − 0.001·|j| − 0.01·|δ̇| − 2·I{stalled};
- ``per_step`` (the paper's equation read literally): r = Φ_t − the same costs.
On a terminal step r is replaced by +100 (success) or −100 (any failure, timeout included; a collision's
−100 is ``RewardConfig.collision_penalty``, raised by a named training preset).
"""

from __future__ import annotations

import math

from densesumo.config import RewardConfig


def potential(v: float, t_m: float, phi_rad: float, in_lane: bool, d: float, cfg: RewardConfig) -> float:
    lane_term = (cfg.end_cost * (1.0 + d)) if in_lane else -(cfg.end_cost * (1.0 - d))
    return (-cfg.v_cost * abs(v - cfg.v_des_mps) - cfg.t_cost * abs(t_m)
            - cfg.phi_cost * abs(phi_rad) * float(in_lane) + lane_term)


def step_reward(phi_now: float, phi_prev: float, jerk: float, steer_rate: float, stalled: bool,
                outcome: str | None, cfg: RewardConfig, *, shield_intervened: bool = False,
                excess_yield_decel: float = 0.0, was_moving: bool = True) -> tuple[float, dict[str, float]]:
    """(reward, its terms). ``phi_*`` are potentials Φ; the shield and courtesy terms are 0 unless asked
    for (an intervention of the env's shield; yielders braking beyond their comfortable deceleration).
    ``stalled`` is the authors' flag; with ``cfg.stall_on_stop_only`` it costs only where the ego ``was_moving``
    before the step (the step it stops), not on each step a standstill is held."""
    shaping = phi_now - phi_prev if cfg.form == "potential" else phi_now
    stalled = stalled and (was_moving or not cfg.stall_on_stop_only)
    terms = {
        "potential": phi_now,
        "shaping": shaping,
        "jerk_cost": -cfg.jerk_cost * abs(jerk),
        "steer_rate_cost": -cfg.steer_rate_cost * abs(steer_rate),
        "stall_penalty": -cfg.stall_penalty * float(stalled),
        "shield_penalty": -cfg.shield_penalty * float(shield_intervened),
        "courtesy_cost": -cfg.courtesy_cost * excess_yield_decel,
        "terminal": 0.0,
    }
    if outcome is not None:
        if outcome == "success":
            terms["terminal"] = cfg.terminal_reward
        else:
            terms["terminal"] = -(cfg.collision_penalty if outcome == "collision" else cfg.terminal_reward)
        return terms["terminal"], terms
    r = (shaping + terms["jerk_cost"] + terms["steer_rate_cost"] + terms["stall_penalty"] + terms["shield_penalty"]
         + terms["courtesy_cost"])
    if not math.isfinite(r):
        raise FloatingPointError(f"non-finite reward {r} from terms {terms}")
    return r, terms

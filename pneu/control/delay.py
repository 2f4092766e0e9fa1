"""The rig's loop delay and the two design rules that follow from it (docs/control.md 2.3).

Every term is a rig quantity of the configuration with its physical origin (PLANT.md 1.3, 5):

| term | value (default config) | origin |
|---|---|---|
| ZOH | period / 2 = 0.5 ms | the DAC holds a command over the tick |
| compute tick | period = 1 ms | the command computed from tick k's reading is written at tick k + 1 |
| spool | 2 zeta / omega_n = 2.23 ms | second-order spool at `valves.bandwidth_hz`, zeta = 0.7 (PLANT.md 1.3): its low-frequency phase is that of this delay |
| line | `valves.line_delay_min_s` .. `line_delay_max_s` = 0 .. 5 ms | valve-to-chamber tube, L / c (2.9 ms per m, PLANT.md 1.3); the mounting is unknown until identified |
| pressure sensor | `sensors.pressure_lag_s` = 1 ms | first-order lag, 3 ms rise (PLANT.md 5): in the pressure loop only |
| speed filter | 1 / (2 pi `best_derivative_filter_hz`) = 0.45 ms | the outer loop's speed estimate: in the outer loop only |

- **Pressure loop** (valve inversion makes it an integrator 2 pi f_p / s behind the delay T_p): its phase
  margin is 90 deg - 360 deg f_p T_p, so f_p = min(`pressure_loop_hz`, (90 deg - PM) / (360 deg T_p,max))
  with PM = `control.pressure_loop_margin_deg` and the **longest** delay the rig may have: the margin
  holds for every delay in the range.
- **Outer loop**: the accelerations it commanded during the last T_o have not acted yet; the PD acts on the
  state predicted ahead by the **shortest** delay the rig may have, round(T_o,min / period) ticks
  (controller._predict). A longer horizon than the true delay undoes motion that has already happened
  (on the delay-free nominal rig a 9-tick horizon against the true 4 raised the cuboid's maximum from 0.47
  to 0.58 mm); a shorter one leaves the rest as plain delay, which the loop has as before.

An identified rig has both bounds at the line delay its measured command-to-pressure dead time (identify's
chambers step: DAC tick + spool + line + sensor lag) leaves over the other terms
(pneu.identified.line_delay_s).
"""

from __future__ import annotations

import math

from pneu.identified import spool_delay_s


def loop_delays_s(cfg, line_delay_s: float) -> tuple[float, float]:
    """(outer loop, pressure loop) total delay in seconds with a given line delay (module table)."""
    c = cfg.control
    common = 0.5 * c.period_s + c.period_s + spool_delay_s(cfg.valves.bandwidth_hz) + line_delay_s
    outer = common + 1.0 / (2.0 * math.pi * c.best_derivative_filter_hz)
    pressure = common + cfg.sensors.pressure_lag_s
    return outer, pressure


def pressure_loop_hz(cfg) -> float:
    """The pressure loop's bandwidth (Hz): the phase-margin rule on its longest delay, at most the
    configured one."""
    _, t_p = loop_delays_s(cfg, cfg.valves.line_delay_max_s)
    margin = math.radians(cfg.control.pressure_loop_margin_deg)
    return min(cfg.control.pressure_loop_hz, (0.5 * math.pi - margin) / (2.0 * math.pi * t_p))


def predictor_ticks(cfg, max_ticks: int) -> int:
    """The outer loop's prediction horizon in ticks: its shortest delay, rounded (at most ``max_ticks``)."""
    t_o, _ = loop_delays_s(cfg, cfg.valves.line_delay_min_s)
    return int(min(max_ticks, max(0, round(t_o / cfg.control.period_s))))

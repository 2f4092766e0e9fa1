"""The simulated rig: physics of valves, chambers, friction and the 3-PUU multibody behind the HAL.

- :mod:`pneu.sim.backend` -- :class:`SimHal`, the HAL backend ``sim`` (channel-level: DAC/ADC codes, counters)
- :mod:`pneu.sim.plant` -- the numba sub-step integrator of the whole 3-axis state
- :mod:`pneu.sim.valve`, :mod:`pneu.sim.chamber`, :mod:`pneu.sim.friction`, :mod:`pneu.sim.multibody` -- physics
- :mod:`pneu.sim.sensors` -- ADC codes and encoder counters from the plant state
- :mod:`pneu.sim.tick` -- the per-tick kernels: one numba call per read() and per write() (sensors, calibration, DAC)
- :mod:`pneu.sim.params` -- every parameter, its range and source tag; ``nominal`` / ``mismatched`` profiles
- :mod:`pneu.sim.faults` -- fault injection
"""

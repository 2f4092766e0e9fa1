"""Every parameter of the simulated rig: nominal value, uncertainty range, source tag, drawn per seed.

Profiles:

- ``nominal``: every parameter at its nominal value (the rig config's value where the config states one,
  otherwise PLANT.md's suggested default). Sensor noise and quantization stay on; sensor offsets and gain
  errors are zero, so the controller's config matches the plant up to the model-structure differences.
- ``mismatched``: every uncertain parameter drawn uniformly across its range from the seed
  (``numpy.random.default_rng(seed)``), independently per axis / valve / sensor.
- ``hard``: the mismatched draws with friction 1.5x, C and b over +-20 % and a 3 ms line delay (PLANT.md 4).

Tags: [S] stated in a source, [D] derived, [U] a starting guess (PLANT.md's convention); the PLANT.md
section follows the tag. ``overrides`` (name -> value or 3 values) replace values after drawing, which is
how the physics tests switch off friction, leakage or wall heat transfer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pneu.errors import ConfigError
from pneu.sim import layout

PROFILES = ("nominal", "mismatched", "hard")

# The "hard" profile (PLANT.md 4, target 4): the mismatched draws, with friction levels 1.5x their nominal,
# C and b drawn over +-20 %, and a 3 ms valve-to-chamber line delay (a 1 m tube, PLANT.md 1.3).
HARD_SCALE = {"coulomb_n": 1.5, "coulomb_per_pa": 1.5, "viscous_n_s_m": 1.5}
HARD_RANGE = {"sonic_conductance_m3_per_s_pa": (-0.2, 0.2), "critical_pressure_ratio": (-0.2, 0.2)}
HARD_VALUE = {"line_delay_s": 0.003}


@dataclass(frozen=True)
class Spec:
    name: str
    kind: str            # "axis" (one per cylinder/valve), "scalar", "sensor" (one per pressure sensor)
    slot: int | None     # index in layout (axis/scalar); None for sensor-side values
    nominal: object      # float or callable(cfg) -> float
    lo: float            # range: relative (rel=True: nominal*(1+lo) .. nominal*(1+hi)) or absolute
    hi: float
    rel: bool
    tag: str
    doc: str


def _c(path):
    def get(cfg):
        sec, key = path.split(".")
        return float(getattr(getattr(cfg, sec), key))
    return get


SPECS: tuple[Spec, ...] = (
    # --- masses (PLANT.md 3.2-3.3; platform and rod masses are estimates in the config)
    Spec("slider_mass_kg", "axis", layout.AX_MS, _c("masses.moving_mass_kg"), -0.2, 0.2, True, "[S] Table 5.1; +-20 % [U]",
         "slider + piston moving mass per axis"),
    Spec("platform_mass_kg", "scalar", layout.SC_MP, _c("masses.platform_mass_kg"), -0.2, 0.2, True, "[U] 3.2",
         "platform + extruder mass"),
    Spec("rod_pair_mass_kg", "scalar", layout.SC_MR, _c("masses.rod_pair_mass_kg"), -0.2, 0.2, True, "[U] 3.2",
         "mass of one limb's rod pair (uniform slender rods, exact inertia, 3.3)"),
    # --- chambers (1.4)
    Spec("dead_volume_a_m3", "axis", layout.AX_V0A, lambda c: c.cylinders.dead_volume_a_cm3 * 1e-6, -0.3, 0.3, True,
         "[U+D] 1.4", "inactive volume of chamber A (upper, P1) incl. port"),
    Spec("dead_volume_b_m3", "axis", layout.AX_V0B, lambda c: c.cylinders.dead_volume_b_cm3 * 1e-6, -0.3, 0.3, True,
         "[U+D] 1.4", "inactive volume of chamber B (lower, P2)"),
    Spec("wall_heat_w_m2k", "scalar", layout.SC_HWALL, 20.0, -0.5, 0.5, True, "[U] 1.4",
         "gas-wall heat-transfer coefficient; gives a ~1 s thermal time constant at mid-stroke"),
    Spec("wall_temperature_k", "scalar", layout.SC_TWALL, _c("pneumatics.air_temperature_k"), -3.0, 3.0, False,
         "[U] 1.4", "cylinder wall temperature (offset in K in the mismatched profile)"),
    # --- valves (1.1, 1.3)
    Spec("sonic_conductance_m3_per_s_pa", "axis", layout.AX_CMAX, _c("valves.sonic_conductance_m3_per_s_pa"), -0.15, 0.15,
         True, "[D] 1.3", "ISO 6358 C at full opening"),
    Spec("critical_pressure_ratio", "axis", layout.AX_B, _c("valves.critical_pressure_ratio"), -0.15, 0.15, True,
         "[U] 1.3", "ISO 6358 b"),
    Spec("dead_band", "axis", layout.AX_DB, 0.02, 0.0, 0.05, False, "[S, low] 1.3",
         "spool overlap as a fraction of half range (0-5 %)"),
    Spec("null_offset", "axis", layout.AX_NULL, 0.0, -0.02, 0.02, False, "[U] 1.3, 5",
         "spool null offset as a fraction of half range"),
    Spec("spool_bandwidth_hz", "axis", layout.AX_WN, _c("valves.bandwidth_hz"), 80.0, 125.0, False, "[U] 1.3",
         "spool 2nd-order natural frequency (stored as rad/s)"),
    Spec("spool_damping", "axis", layout.AX_ZETA, 0.7, 0.6, 0.8, False, "[U] 1.3", "spool damping ratio"),
    Spec("valve_hysteresis", "axis", layout.AX_HYST, 0.0, 0.0, 0.003, False, "[U] 1.3, 5",
         "spool hysteresis: half-width of a backlash band on the command (fraction of half range)"),
    Spec("leak_fraction", "axis", layout.AX_LEAK, 0.02, 0.01, 0.03, False, "[U] 1.3",
         "laminar leakage conductance on every valve edge, as a fraction of C_max"),
    Spec("seal_leak_m3_per_s_pa", "axis", layout.AX_CAB, 2e-11, 0.5e-11, 4e-11, False, "[U] 1.4",
         "piston-seal leak between chambers A and B (small)"),
    Spec("laminar_ratio", "scalar", layout.SC_RLAM, 0.995, 0.995, 0.999, False, "[S] 1.1",
         "ISO 6358 laminar transition pressure ratio"),
    # --- supply (5)
    Spec("regulator_pa", "scalar", layout.SC_PREG, lambda c: c.pneumatics.supply_bar_abs * 1e5, -0.15e5, 0.15e5, False,
         "[S] Table 5.1; +-0.15 bar [U] 5", "regulator set pressure (abs)"),
    Spec("supply_line_conductance_m3_per_s_pa", "scalar", layout.SC_CREG, 4e-8, -0.3, 0.3, True, "[U] 5",
         "regulator + shared line; ~0.25 bar droop when all three valves draw fully"),
    Spec("supply_line_volume_m3", "scalar", layout.SC_VLINE, 1e-4, -0.3, 0.3, True, "[U] 5",
         "volume of the shared supply line and manifold"),
    # --- friction (2)
    Spec("coulomb_n", "axis", layout.AX_FC0, 8.0, -0.3, 0.3, True, "[U] 2.2",
         "Coulomb friction at zero gauge pressure (seals + band)"),
    Spec("coulomb_per_pa", "axis", layout.AX_FCP, 2e-5, -0.3, 0.3, True, "[S form, U value] 2.1",
         "Coulomb rise with p_A + p_B (gauge): ~20 N total at 3 bar gauge per chamber"),
    Spec("breakaway_ratio", "axis", layout.AX_KBRK, 1.45, 1.3, 1.6, False, "[U] 2.2", "F_S / F_C"),
    Spec("stribeck_m_s", "axis", layout.AX_VS, 0.015, 0.005, 0.03, False, "[U] 2.2", "Stribeck velocity"),
    Spec("bristle_stiffness_n_m", "axis", layout.AX_SIG0, 3e5, 1e5, 1e6, False, "[U] 2.2", "LuGre sigma0"),
    Spec("bristle_damping_n_s_m", "axis", layout.AX_SIG1, 0.0, 0.0, 0.0, False, "[U] 2.2",
         "LuGre sigma1; 0 means 2 sqrt(sigma0 m_slider) (critical bristle damping)"),
    Spec("viscous_n_s_m", "axis", layout.AX_SIG2, 60.0, -0.3, 0.3, True, "[U] 2.2", "viscous friction sigma2"),
    Spec("guide_mu", "axis", layout.AX_MU, 0.01, 0.005, 0.02, False, "[U] 2.2", "ball-guide friction on |N|"),
    Spec("ripple", "axis", layout.AX_RIP, 0.0, 0.0, 0.08, False, "[U] 2.2", "relative Coulomb ripple along the stroke"),
    Spec("ripple_phase_rad", "axis", layout.AX_RIPPH, 0.0, 0.0, 2 * math.pi, False, "[U] 2.2", "ripple phase"),
    Spec("ripple_wavelength_m", "scalar", layout.SC_RIPWL, 0.05, 0.03, 0.1, False, "[U] 2.2", "ripple wavelength"),
    # --- end stops (3.3: "end stops at both ends of every stroke")
    Spec("stop_stiffness_n_m", "scalar", layout.SC_KSTOP, 2e6, 0.0, 0.0, True, "[U]", "end-stop spring"),
    Spec("stop_damping_n_s_m", "scalar", layout.SC_CSTOP, 2000.0, 0.0, 0.0, True, "[U]", "end-stop damper"),
    # --- sensors (5)
    Spec("encoder_scale", "axis", layout.AX_ENC, 1.0, -20e-6, 20e-6, False, "[U] 5", "encoder scale factor 1 +- 20 ppm"),
    Spec("pressure_lag_s", "scalar", layout.SC_TAUP, 1e-3, 0.8e-3, 1.2e-3, False, "[S] 5 (3 ms rise)",
         "pressure-sensor first-order lag"),
    Spec("pressure_offset_bar", "sensor", None, 0.0, -0.15, 0.15, False, "[S] 5 (+-1.5 % FS)",
         "pressure-sensor offset"),
    Spec("pressure_gain", "sensor", None, 1.0, -0.005, 0.005, False, "[U] 5", "pressure-sensor gain (1 +- 0.5 %)"),
    Spec("pressure_noise_bar", "scalar", None, 0.0075, 0.005, 0.01, False, "[U] 5",
         "pressure white noise RMS (0.05-0.1 % FS)"),
    Spec("ambient_pa", "scalar", layout.SC_PATM, lambda c: c.pneumatics.ambient_bar_abs * 1e5, -1000.0, 1000.0, False,
         "[U] 5", "true ambient pressure (the sensors read gauge against it)"),
    Spec("line_delay_s", "scalar", None, 0.0, 0.0, 0.0, True, "[D] 1.3",
         "valve-to-chamber tube delay, modelled as a dead time on the valve command (3 ms in 'hard')"),
    Spec("baumgarte_rad_s", "scalar", layout.SC_BAUM, 200.0, 0.0, 0.0, True, "[D]",
         "constraint stabilisation frequency (positions are also projected each sub-step)"),
    Spec("friction_on", "scalar", layout.SC_FRICTION, 1.0, 0.0, 0.0, True, "-", "1 = LuGre + guide friction on"),
)

SPEC_BY_NAME = {s.name: s for s in SPECS}


class SimParams:
    """The drawn parameter set: arrays the kernels read plus a per-sensor block for the Python side."""

    def __init__(self, cfg, profile: str = "nominal", seed: int = 0, overrides: dict | None = None):
        if profile not in PROFILES:
            raise ConfigError(f"sim profile {profile!r}: use one of {', '.join(PROFILES)}")
        self.profile, self.seed = profile, int(seed)
        rng = np.random.default_rng([int(seed), 0x5EED])
        self.axis = np.zeros((layout.NAX, 3))
        self.scalars = np.zeros(layout.NSC)
        self.pressure_offset_bar = np.zeros((3, 2))
        self.pressure_gain = np.ones((3, 2))
        self.pressure_noise_bar = 0.0
        self.line_delay_s = 0.0
        self.values: dict[str, np.ndarray | float] = {}
        hard = profile == "hard"
        for spec in SPECS:
            nominal = spec.nominal(cfg) if callable(spec.nominal) else float(spec.nominal)
            if hard:
                nominal *= HARD_SCALE.get(spec.name, 1.0)
            lo, hi = HARD_RANGE.get(spec.name, (spec.lo, spec.hi)) if hard else (spec.lo, spec.hi)
            shape = {"axis": (3,), "scalar": (), "sensor": (3, 2)}[spec.kind]
            if hard and spec.name in HARD_VALUE:
                value = HARD_VALUE[spec.name]
            elif profile != "nominal" and lo != hi:
                draw = rng.uniform(lo, hi, size=shape)
                value = nominal * (1.0 + draw) if spec.rel else (
                    draw if spec.name in _ABSOLUTE_DRAWS else nominal + draw)
            else:
                value = np.full(shape, nominal) if shape else nominal
            self._set(spec, value)
        for name, value in (overrides or {}).items():
            spec = SPEC_BY_NAME.get(name)
            if spec is None:
                raise ConfigError(f"sim parameter override {name!r} is unknown")
            self._set(spec, value)
        # geometry and constants straight from the rig config (exact, not uncertain here)
        g, cyl, pn = cfg.geometry, cfg.cylinders, cfg.pneumatics
        sc = self.scalars
        sc[layout.SC_G] = cfg.masses.gravity_m_per_s2
        sc[layout.SC_BORE] = cyl.bore_mm * 1e-3
        sc[layout.SC_AREA] = math.pi * (sc[layout.SC_BORE] / 2) ** 2
        sc[layout.SC_STROKE] = cyl.stroke_mm * 1e-3
        sc[layout.SC_ORIGIN] = cyl.stroke_origin_mm * 1e-3
        sc[layout.SC_ROD] = g.rod_length_mm * 1e-3
        sc[layout.SC_R] = pn.gas_constant_j_per_kg_k
        sc[layout.SC_KAPPA] = pn.heat_ratio
        sc[layout.SC_TSUP] = pn.air_temperature_k
        sc[layout.SC_BREG] = 0.3
        ax = self.axis
        ax[layout.AX_WN] = 2 * math.pi * ax[layout.AX_WN]  # stored in rad/s
        need = ax[layout.AX_SIG1] <= 0.0
        ax[layout.AX_SIG1] = np.where(need, 2.0 * np.sqrt(ax[layout.AX_SIG0] * ax[layout.AX_MS]), ax[layout.AX_SIG1])

    def _set(self, spec: Spec, value) -> None:
        if spec.kind == "axis":
            arr = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
            self.axis[spec.slot] = arr
            self.values[spec.name] = arr
        elif spec.kind == "sensor":
            arr = np.broadcast_to(np.asarray(value, dtype=float), (3, 2)).copy()
            if spec.name == "pressure_offset_bar":
                self.pressure_offset_bar = arr
            else:
                self.pressure_gain = arr
            self.values[spec.name] = arr
        else:
            v = float(value)
            if spec.slot is not None:
                self.scalars[spec.slot] = v
            else:  # Python-side scalars: pressure_noise_bar, line_delay_s
                setattr(self, spec.name, v)
            self.values[spec.name] = v

    def describe(self) -> dict:
        """Name -> drawn value(s) as plain lists, for reports and the docs."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.values.items()}


# Specs whose range is absolute (the drawn value replaces the nominal instead of offsetting it).
_ABSOLUTE_DRAWS = {"dead_band", "spool_bandwidth_hz", "spool_damping", "valve_hysteresis", "leak_fraction",
                   "seal_leak_m3_per_s_pa", "laminar_ratio", "breakaway_ratio", "stribeck_m_s",
                   "bristle_stiffness_n_m", "guide_mu", "ripple", "ripple_phase_rad", "ripple_wavelength_m",
                   "encoder_scale_abs", "pressure_lag_s", "pressure_noise_bar"}

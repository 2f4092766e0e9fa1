"""Calibration: the one place where raw card quantities become physical units and back.

Both the PCI backend and the simulated rig convert through these functions, so the simulated rig
exercises exactly the arithmetic the real cards need (12-bit DAC/ADC codes, 32-bit encoder counts).

Code scaling: the Advantech manuals' tables use full scale / 4096 (0xFFF -> 9.9976 V on 0-10 V);
Advantech's own driver and comedilib use / 4095. We use 4096 everywhere (REGISTERS.md 3.2, 4.2);
the difference is under 1 LSB (2.44 mV, 244 Pa).
"""

from __future__ import annotations

import numpy as np

DAC_CODES = 4096
ADC_CODES = 4096
COUNTER_MODULUS = 1 << 32


class Calibration:
    """Conversions for one rig, read from the configuration once."""

    def __init__(self, cfg):
        v, s, p, c = cfg.valves, cfg.sensors, cfg.pneumatics, cfg.cylinders
        self.dac_full_scale_v = 10.0  # PCI-1720U range code 1: 0..10 V
        self.adc_full_scale_v = 10.0  # PCI-1710UL range word 0x0010: 0..10 V unipolar
        self.valve_min_v = v.min_v
        self.valve_max_v = v.max_v
        self.valve_centre_v = v.centre_v
        self.bar_per_v = s.pressure_full_scale_bar / s.pressure_full_scale_v
        self.pressure_full_scale_bar = s.pressure_full_scale_bar
        self.ambient_bar_abs = p.ambient_bar_abs
        self.mm_per_count = s.encoder_resolution_um / 1000.0
        self.count_sign = 1 if s.encoder_counts_increase_downward else -1
        self.stroke_mm = c.stroke_mm
        self.centre_code = self.volts_to_dac(self.valve_centre_v)

    # --- valve outputs (PCI-1720U, 12 bit, 0-10 V)
    def volts_to_dac(self, volts):
        """12-bit code for a valve voltage; clipped to the valve's range, then to the DAC's codes."""
        v = np.clip(np.asarray(volts, dtype=float), self.valve_min_v, self.valve_max_v)
        code = np.clip(np.rint(v * DAC_CODES / self.dac_full_scale_v), 0, DAC_CODES - 1).astype(np.int64)
        return int(code) if code.ndim == 0 else code

    def dac_to_volts(self, code):
        return np.asarray(code, dtype=float) * (self.dac_full_scale_v / DAC_CODES)

    def volts_to_dac_into(self, volts, out) -> None:
        """volts_to_dac for the per-tick path: the same arithmetic (clip to the valve range, rint of
        v * 4096 / full scale, clip to the codes) written into ``out`` (int64) without allocating.
        Python's round() is round-half-even like np.rint. The caller rejects non-finite volts first."""
        lo, hi, scale_max = self.valve_min_v, self.valve_max_v, DAC_CODES - 1
        for i in range(len(out)):
            v = float(volts[i])
            v = lo if v < lo else (hi if v > hi else v)
            code = round(v * DAC_CODES / self.dac_full_scale_v)
            out[i] = 0 if code < 0 else (scale_max if code > scale_max else code)

    def kernel_constants(self) -> dict:
        """The float constants of the per-tick conversions, for compiled code that repeats them operation for
        operation (pneu.sim.tick): volts_to_dac = clip(rint(clip(v, valve_min_v, valve_max_v) * dac_codes /
        dac_full_scale_v), 0, dac_codes - 1); dac_to_volts = code * dac_v_per_code; adc_to_bar =
        (code * adc_v_per_code) * bar_per_v; counts_to_mm = float(counts - zero) * mm_per_count_signed."""
        return {"valve_min_v": float(self.valve_min_v), "valve_max_v": float(self.valve_max_v),
                "dac_codes": float(DAC_CODES), "dac_full_scale_v": float(self.dac_full_scale_v),
                "dac_v_per_code": self.dac_full_scale_v / DAC_CODES,
                "adc_v_per_code": self.adc_full_scale_v / ADC_CODES, "bar_per_v": float(self.bar_per_v),
                "mm_per_count_signed": self.count_sign * self.mm_per_count}

    # --- pressure inputs (PCI-1710UL, 12 bit, 0-10 V, SDE1 0-10 bar gauge)
    def adc_to_volts(self, code):
        return np.asarray(code, dtype=float) * (self.adc_full_scale_v / ADC_CODES)

    def volts_to_bar(self, volts):
        """Gauge pressure (bar) from the sensor voltage."""
        return np.asarray(volts, dtype=float) * self.bar_per_v

    def bar_to_volts(self, bar):
        return np.asarray(bar, dtype=float) / self.bar_per_v

    def adc_to_bar(self, code):
        return self.volts_to_bar(self.adc_to_volts(code))

    def adc_to_bar_into(self, code, out) -> None:
        """adc_to_bar into a float array ``out`` of the same shape, without allocating (same two products)."""
        np.multiply(code, self.adc_full_scale_v / ADC_CODES, out=out)
        np.multiply(out, self.bar_per_v, out=out)

    def volts_to_adc(self, volts):
        """What the ADC reads for an input voltage: quantized and clipped to 0..4095 (for simulators)."""
        code = np.clip(np.floor(np.asarray(volts, dtype=float) * ADC_CODES / self.adc_full_scale_v), 0, ADC_CODES - 1)
        return code.astype(np.int64)

    def gauge_to_abs_pa(self, bar_gauge):
        return (np.asarray(bar_gauge, dtype=float) + self.ambient_bar_abs) * 1e5

    def abs_pa_to_gauge_bar(self, pa_abs):
        return np.asarray(pa_abs, dtype=float) / 1e5 - self.ambient_bar_abs

    # --- encoders (PCI-6601, 32-bit counters, 1 um per count after X4 decoding)
    @staticmethod
    def unwrap_counts(previous: int, raw: int) -> int:
        """Extend a 32-bit counter reading past the wrap: the change modulo 2^32, taken as signed."""
        delta = (int(raw) - int(previous)) % COUNTER_MODULUS
        if delta >= COUNTER_MODULUS // 2:
            delta -= COUNTER_MODULUS
        return int(previous) + delta

    @staticmethod
    def signed32(raw: int) -> int:
        raw = int(raw) & (COUNTER_MODULUS - 1)
        return raw - COUNTER_MODULUS if raw >= COUNTER_MODULUS // 2 else raw

    def counts_to_mm(self, counts, zero_counts=0):
        """Piston position y (mm, 0 at the upper end) from extended counts and the homed zero."""
        return (np.asarray(counts, dtype=float) - zero_counts) * (self.count_sign * self.mm_per_count)

    def counts_to_mm_into(self, counts, zero_counts, out) -> None:
        """counts_to_mm into a float array ``out`` without allocating (exact for |counts| < 2^53)."""
        np.subtract(counts, zero_counts, out=out, casting="unsafe")
        np.multiply(out, self.count_sign * self.mm_per_count, out=out)

    def mm_to_counts(self, y_mm, zero_counts=0):
        """Counts an ideal encoder shows at piston position y (for simulators and homing)."""
        return np.rint(np.asarray(y_mm, dtype=float) / (self.count_sign * self.mm_per_count)).astype(np.int64) + zero_counts

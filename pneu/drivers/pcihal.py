"""The PCI backend (HAL name ``pci``): the rig's three cards through the comedi-free drivers of this package.

Per tick (the contract in :mod:`pneu.hal.base`):

- ``read()``: latch the three encoder counters (PCI-6601, REGISTERS.md 5.7), one software-triggered pass
  over the pressure channels with a tag check on every sample (PCI-1710UL, 4.3), the DI word; the
  Feedback is filled in place. A timeout, a wrong tag or a FIFO overrun is a HalFault: the backend goes
  to ERROR with the valves centred, never returning a stale value.
- ``write(valve_v, extruder_on)``: three codes into the PCI-1720U's latches and one strobe, so the three
  valves change together (3.3), and the extruder DO bit when it changes.
- ``safe()``: the centring sequence of :meth:`Pci1720.centre` and the extruder bit off.

Opening puts every valve at 5 V before anything else touches the rig: the PCI-1720U powers up on its 0-5 V
range at 0 V, a fully open MPYE-5 (REGISTERS.md 3.2). Each card is enabled (sysfs ``enable``) and must then
answer before it is trusted: the PCI-1720U's range register reads back what the centring wrote, the
PCI-1710UL shows an empty FIFO and answers one conversion with the right tag, the PCI-6601's MITE chip
signature reads right. A card that does not answer (decoding off: writes lost, reads all-ones) is a
one-line HalFault naming the card and its address, and the open fails. Only after the valve card answered
are the PCI-1710UL (DO off first) and the PCI-6601 opened and set up, so that ``read()`` works from
INACTIVE on. ``configure()`` switches the valve
card to synchronized mode and checks the counters are armed.

``regions`` injects the register regions (the emulators in tests); ``emulator_file`` builds file-backed
emulators (the kill -9 test, demos without cards). Without either, the cards are found in sysfs.
"""

from __future__ import annotations

import time

import numpy as np

from pneu.drivers.pci1710 import DEFAULT_TIMEOUT_S, RANGE_0_10V, Pci1710
from pneu.drivers.pci1720 import Pci1720
from pneu.drivers.pci6601 import Pci6601
from pneu.hal.base import Feedback, Hal, HalFault
from pneu.hal.calibration import DAC_CODES, Calibration


class PciHal(Hal):
    name = "pci"

    def __init__(self, cfg, regions=None, emulator_file=None, sysfs_root="/sys",
                 adc_timeout_s: float = DEFAULT_TIMEOUT_S, ai_mux_per_channel=False):
        super().__init__(cfg)
        # a card whose software trigger does not advance the MUX (docs/bring-up.md, "mux_advance")
        self._ai_mux_per_channel = str(ai_mux_per_channel).lower() in ("1", "true", "yes")
        daq = cfg.daq
        self.cal = Calibration(cfg)
        self.valve_channels = tuple(daq.valve_channels)
        self.pressure_channels = tuple(tuple(p) for p in daq.pressure_channels)
        self.extruder_bit = int(daq.extruder_do_bit)
        self.encoder_counters = tuple(daq.encoder_counters)
        self._daq_cfg = daq
        self._regions = regions
        self._emulator_file = emulator_file
        # the cards themselves, found in sysfs: not injected register regions or file-backed emulators
        self.physical = regions is None and emulator_file is None
        self._sysfs_root = sysfs_root
        self._adc_timeout_s = float(adc_timeout_s)
        self.emulated = None  # EmulatedCards when built from emulator_file
        self.ao: Pci1720 | None = None
        self.ai: Pci1710 | None = None
        self.counter: Pci6601 | None = None
        self._opener = None
        used = [c for pair in self.pressure_channels for c in pair]
        self.scan_first, self.scan_last = min(used), max(used)
        # index into one scan pass of each (axis, chamber) pressure, in Feedback.pressures_bar order
        self._pressure_index = [c - self.scan_first for c in used]
        self._scan_codes = [0] * (self.scan_last - self.scan_first + 1)
        self._raw = [0, 0, 0]
        self._ext = [0, 0, 0]
        self._mm_per_count = self.cal.count_sign * self.cal.mm_per_count
        self._bar_per_code = float(self.cal.adc_to_bar(1))
        self._centre_code = int(self.cal.centre_code)
        self._extruder_on = False
        self._flat_pressures = self.feedback.pressures_bar.reshape(-1)  # a view: filled in place
        self._volts_buf = np.empty(3)
        self._finite_buf = np.empty(3, dtype=bool)
        self._codes = np.empty(3, dtype=np.int64)

    # ------------------------------------------------------------------ lifecycle hooks
    def _do_open(self) -> None:
        try:
            self._open_cards()
        except BaseException:
            self._centre_what_is_open()
            self._release()
            raise

    def _open_cards(self) -> None:
        regions = self._regions
        if regions is None and self._emulator_file is not None:
            from pneu.drivers.emulators import EmulatedCards
            self.emulated = EmulatedCards(self._emulator_file, create=True)
            regions = self.emulated.regions()
        if regions is not None:
            ao_region = regions.ao
            where = dict(regions.addresses)
        else:
            from pneu.drivers.discovery import CardOpener
            self._opener = CardOpener(self._daq_cfg, self._sysfs_root)
            ao_region = self._opener.open_ao()  # decoding enabled (sysfs `enable`) by the opener
            where = self._opener.found
        # 1. valves to centre before anything else (REGISTERS.md 3.2: power-up is 0 V = fully open), then
        #    confirm the card took it: with decoding off the writes are lost and reads are all-ones
        self.ao = Pci1720(ao_region, self.valve_channels, address=where.get("pci1720", "?"))
        self.ao.verify(self.ao.centre(self._centre_code))
        # 2. extruder off, the card answers a conversion, pressure channels 0-10 V unipolar, scan armed
        ai_region = regions.ai if regions is not None else self._opener.open_ai()
        self.ai = Pci1710(ai_region, timeout_s=self._adc_timeout_s, address=where.get("pci1710", "?"))
        self.ai.reset()
        self._extruder_on = False
        for channel in range(self.scan_first, self.scan_last + 1):
            self.ai.set_range(channel, RANGE_0_10V)
        self.ai.verify(self.scan_first)
        self.ai.mux_advances = not self._ai_mux_per_channel
        self.ai.start_scan(self.scan_first, self.scan_last)
        # 3. encoders: the MITE answers, its window onto BAR1, board init, three X4 decoders from 0
        if regions is not None:
            mite, tio, phys, length = regions.mite, regions.tio, regions.tio_phys, regions.tio_len
        else:
            mite, tio, phys, length = self._opener.open_counter()
        self.counter = Pci6601(mite, tio, phys, length, self.encoder_counters, address=where.get("pci6601", "?"))
        self.counter.verify()
        self.counter.setup_mite()
        self.counter.init_board()
        self.counter.setup_encoders(0)
        self.counter.latch_counts(self._raw)
        for i in range(3):
            self._ext[i] = self.cal.signed32(self._raw[i])

    def _do_configure(self) -> None:
        # synchronized update: all three valves change on one strobe per tick (REGISTERS.md 3.3)
        self.ao.set_sync_mode(True)
        self.ao.centre(self._centre_code)
        for c in self.encoder_counters:
            if not self.counter.is_armed(c):
                raise HalFault(f"PCI-6601: counter {c} is no longer armed")

    def _do_read(self) -> Feedback:
        fb = self.feedback
        raw, ext = self._raw, self._ext
        self.counter.latch_counts(raw)
        fb.t_s = time.monotonic()
        unwrap = Calibration.unwrap_counts
        counts, pistons, zero = fb.counts, fb.pistons_mm, self.zero_counts
        for i in range(3):
            e = unwrap(ext[i], raw[i])
            ext[i] = e
            counts[i] = e
            pistons[i] = (e - int(zero[i])) * self._mm_per_count
        codes = self._scan_codes
        self.ai.read_scan(codes)
        flat, k = self._flat_pressures, self._bar_per_code
        for j, idx in enumerate(self._pressure_index):
            flat[j] = codes[idx] * k
        fb.digital_in = self.ai.read_di()
        fb.seq += 1
        return fb

    def valve_codes(self, valve_v) -> np.ndarray:
        """DAC codes of three valve voltages, in a reused buffer (no allocation per tick).

        The same operations, in the same order, as :meth:`Calibration.volts_to_dac` (clip to the valve range,
        * 4096 / 10, round half to even, clip to 0..4095), so the codes are identical to it bit for bit.
        """
        buf = self._volts_buf
        buf[:] = valve_v
        if not np.isfinite(buf, out=self._finite_buf).all():
            raise HalFault(f"valve command must be 3 finite voltages, got {list(buf)!r}")
        cal = self.cal
        np.clip(buf, cal.valve_min_v, cal.valve_max_v, out=buf)
        np.multiply(buf, DAC_CODES, out=buf)
        np.divide(buf, cal.dac_full_scale_v, out=buf)
        np.rint(buf, out=buf)
        np.clip(buf, 0, DAC_CODES - 1, out=buf)
        self._codes[:] = buf
        return self._codes

    def _do_write(self, valve_v, extruder_on: bool) -> None:
        try:
            codes = self.valve_codes(valve_v)
        except ValueError:  # wrong shape
            raise HalFault(f"valve command must be 3 finite voltages, got {valve_v!r}") from None
        self.ao.write_codes(codes.tolist())
        if extruder_on != self._extruder_on:
            self.ai.set_do_bit(self.extruder_bit, extruder_on)
            self._extruder_on = extruder_on

    def _do_safe(self) -> None:
        errors = []
        if self.ao is not None:
            try:
                self.ao.centre(self._centre_code)
            except Exception as exc:  # keep going: the extruder must still go off
                errors.append(f"valves: {exc}")
        if self.ai is not None:
            try:
                self.ai.write_do(self.ai.do_shadow & ~(1 << self.extruder_bit))
                self._extruder_on = False
            except Exception as exc:
                errors.append(f"extruder: {exc}")
        if errors:
            raise HalFault("safe state not reached: " + "; ".join(errors))

    def _do_close(self) -> None:
        if self.ai is not None:
            try:
                self.ai.stop()
            except Exception:
                pass
        self._release()

    # ------------------------------------------------------------------ helpers
    def _centre_what_is_open(self) -> None:
        try:
            self._do_safe()
        except Exception:
            pass

    def _release(self) -> None:
        if self._opener is not None:
            self._opener.close()
            self._opener = None
        if self.emulated is not None:
            self.emulated.close()
            self.emulated = None
        self.ao = self.ai = self.counter = None


class EmulatedPciHal(PciHal):
    """PciHal on the register emulators (``pneu.drivers.pcihal:EmulatedPciHal`` as a backend name).

    ``analog_in(channel) -> volts`` feeds the PCI-1710UL inputs (default: the emulator's ``input_v`` array,
    0 V = 0 bar gauge); ``state_file`` keeps the outputs in a shared file; ``decoding_off`` names cards
    that do not decode their addresses (the refused-on-open tests). ``self.cards`` is the
    :class:`pneu.drivers.emulators.EmulatedCards` (move encoders, set inputs, inspect outputs and logs).
    """

    name = "pci-emu"

    def __init__(self, cfg, analog_in=None, state_file=None, log: bool = True, decoding_off=(), **options):
        from pneu.drivers.emulators import EmulatedCards
        self.cards = EmulatedCards(state_file, create=True, analog_in=analog_in, log=log)
        if isinstance(decoding_off, str):  # pneud --hal-opt decoding_off=pci1720,pci6601
            decoding_off = [k for k in decoding_off.split(",") if k]
        self.cards.decoding_off(*decoding_off)
        super().__init__(cfg, regions=self.cards.regions(), **options)


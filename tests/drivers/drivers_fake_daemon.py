"""Acts as pneud mid-print for the kill -9 test: PciHal on file-backed emulators, off-centre valves, extruder on.

usage: python drivers_fake_daemon.py STATE_FILE
Prints PRINTING once the first off-centre tick is out, then runs 1 kHz ticks until killed.
"""

import math
import sys
import time

from pneu import config
from pneu.drivers.pcihal import PciHal

hal = PciHal(config.default(), emulator_file=sys.argv[1])
hal.start()
tick = 0
while True:
    hal.read()
    phase = 2 * math.pi * tick / 500
    hal.write([7.5 + math.sin(phase), 2.5 - math.sin(phase), 6.5], True)
    if tick == 0:
        print("PRINTING", flush=True)
    tick += 1
    time.sleep(0.001)

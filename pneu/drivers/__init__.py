"""Comedi-free register-level drivers for the rig's three PCI cards (REGISTERS.md).

- :mod:`pneu.drivers.regions`    register access objects (I/O-port BAR, memory BAR, shared file, memory)
- :mod:`pneu.drivers.discovery`  finding the cards in sysfs and opening their BARs
- :mod:`pneu.drivers.pci1720`    Advantech PCI-1720U, valve voltages
- :mod:`pneu.drivers.pci1710`    Advantech PCI-1710UL, chamber pressures, extruder DO, DI
- :mod:`pneu.drivers.pci6601`    NI PCI-6601, three X4 quadrature encoders
- :mod:`pneu.drivers.emulators`  register-level emulators of the three cards (tests, benches, kill -9 test)

Every driver takes its register region as an injected object with ``read8/16/32(offset)`` and
``write8/16/32(offset, value)``, so the same driver code runs on the cards and on the emulators.
"""

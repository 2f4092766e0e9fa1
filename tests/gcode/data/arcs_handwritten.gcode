; Hand-written (not from a slicer): G2/G3 arcs for pneu's arc linearization tests. Centre (0, 0), r 10.
G21
G90
M83 ; relative E
G1 X10 Y0 Z0.3 F3000 ; line 5: travel to the start
G3 X0 Y10 I-10 J0 E0.8 F1200 ; line 6: CCW quarter from 0 to 90 deg, I/J form
G2 X0 Y-10 I0 J-10 E1.6 ; line 7: CW half from 90 deg through 0 to -90 deg
G2 X0 Y-10 I0 J10 E3.1 ; line 8: CW full circle (end = start)
G3 X10 Y0 R10 E0.8 ; line 9: R > 0, the 90 deg minor arc CCW from -90 to 0 deg
G3 X0 Y-10 R-10 E2.4 ; line 10: R < 0, the 270 deg major arc CCW from 0 back to -90 deg
G3 X0 Y-10 Z0.9 I0 J10 E3.1 ; line 11: helical full circle CCW climbing 0.6 mm
G1 X0 Y-10 Z1.2 ; line 12: travel up
(a parenthesis comment line)
G1 X10 Y-10 E0.5 ; line 14: a line on the next layer

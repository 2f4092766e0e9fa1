#!/bin/sh
# Re-slice the committed meshes exactly as the committed G-code was made (see README.md).
# Needs Debian bookworm's prusa-slicer 2.5.0, slic3r 1.3.0, cura-engine 4.13.0 and, for Cura's printer
# definitions, the cura package's resources unpacked (apt-get download cura; dpkg-deb -x cura_*.deb DIR).
set -eu
CURA_DEFS=${CURA_DEFS:-/tmp/cura_pkg/x/usr/share/cura/resources/definitions}
export CURA_ENGINE_SEARCH_PATH="$CURA_DEFS:$CURA_DEFS/../extruders"
prusa-slicer --export-gcode -o plate_prusa.gcode --layer-height 0.3 --first-layer-height 0.3 \
    --retract-lift 0.4 --use-relative-e-distances --skirts 1 plate_20x20x2.stl
prusa-slicer --export-gcode -o lbracket_prusa.gcode --layer-height 0.3 --first-layer-height 0.3 \
    --fill-density 20% lbracket_30x20x1p5.stl
CuraEngine slice -j "$CURA_DEFS/fdmprinter.def.json" -s machine_width=200 -s machine_depth=200 \
    -s layer_height=0.3 -s layer_height_0=0.3 -s retraction_hop_enabled=true \
    -l lbracket_30x20x1p5.stl -o lbracket_cura.gcode > /dev/null 2>&1
slic3r --gcode-comments --layer-height 0.3 --first-layer-height 0.3 --print-center 100,100 \
    --retract-lift 0.4 -o disc_slic3r.gcode disc_r8x1p5.stl

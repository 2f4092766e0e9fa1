"""Identification of the rig (issue 16, docs/identify.md): bounded experiments played by the daemon's loop
(pneu.rt.program), estimators that invert the plant equations of PLANT.md, and the result file
(pneu.identified). The same experiment code runs on the rig through pneud and headless in virtual time."""

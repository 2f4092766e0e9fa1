"""What runs every tick of pneud's loop: the loop, its kernels, machine states, safety and plausibility
checks, homing, the shared memory between the loop and the API process, the path streamer, and the
headless runner that steps the same loop in-process (`pneuctl sim`, tests, benchmarks)."""

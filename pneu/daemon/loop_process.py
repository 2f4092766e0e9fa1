"""The loop process of pneud: forked by the API process before it opens any socket, it brings the HAL
up, picks the controller, warms every code path a tick uses, keeps the garbage collector out of the loop,
and runs :class:`pneu.rt.loop.RtLoop` until told to stop; on any way out the HAL is made safe first.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time

import numpy as np

from pneu.rt import kernels
from pneu.rt import linux
from pneu.rt import shm
from pneu.rt.loop import RtLoop, log
from pneu.rt.states import Fault, State

_ST = shm.STATUS_SLOT


def make_controller(cfg, kin, scheme: str = "best"):
    """The project's controller (pneu.control.controller, scheme "best" or "thesis"), or the documented
    fallback P loop (scheme "fallback", or when pneu.control cannot be imported)."""
    if scheme != "fallback":
        try:
            from pneu.control.controller import Controller
            return Controller(cfg, kin, scheme=scheme), f"pneu.control.controller ({scheme})"
        except ImportError as exc:
            log(f"WARNING: pneu.control.controller unavailable ({exc}); using the fallback P loop")
    from pneu.control.fallback import FallbackController
    return FallbackController(cfg, kin), "fallback P loop"


def _realtime_setup(cfg, shared: shm.Shared) -> None:
    """Locked memory, SCHED_FIFO and the CPU pin; each failure is a warning in the log and the status,
    never a stop (the daemon runs without real-time rights, and says so)."""
    ok_m, msg_m = linux.lock_memory()
    if cfg.daemon.rt_fifo:
        ok_f, msg_f = linux.set_fifo(cfg.daemon.rt_priority)
    else:
        ok_f, msg_f = False, "SCHED_FIFO not requested (daemon.rt_fifo false, pneud --best-effort)"
    shared.status[_ST["rt_mlock"]] = 1.0 if ok_m else 0.0
    shared.status[_ST["rt_fifo"]] = 1.0 if ok_f else 0.0
    for ok, msg in ((ok_m, msg_m), (ok_f, msg_f)):
        log(msg if ok else "WARNING: " + msg)
    if cfg.daemon.rt_cpu >= 0:
        ok, msg = linux.set_affinity(cfg.daemon.rt_cpu)
        log(msg if ok else "WARNING: " + msg)


def _warm_up(cfg, hal, controller, loop: RtLoop, virtual: bool) -> None:
    """Run every code path the tick uses (HAL read/write, controller, checks; numba code compiled or
    loaded from its cache) 200 times on centred valves, then start the checks afresh with outputs safe."""
    from pneu import kernelcache
    line = kernelcache.announcement(("loop",), "pneud")
    if line is not None:
        log(line + "; the loop starts, and READY is reported, after it")
        kernelcache.purge("loop")  # a stale stamp: never load a kernel compiled against other constants
    centre = np.full(3, cfg.valves.centre_v)
    kernels.warm_up()
    for _ in range(200):
        fb = hal.read()
        controller.reset(fb)
        controller.step(fb, fb.pistons_mm, np.zeros(3), np.zeros(3), cfg.control.period_s)
        loop.safety.check(fb, cfg.control.period_s, fb.pistons_mm, np.zeros(3), True)
        loop.plaus.check(fb, centre, fb.pistons_mm, fb.pistons_mm, np.zeros(3), cfg.control.period_s)
        hal.write(centre, False)
        if not virtual:
            time.sleep(cfg.control.period_s)
    controller.reset(hal.read())
    loop.safety.reset()
    loop.plaus.reset()
    hal.safe()
    kernelcache.watch_compiles(lambda name: log(f"WARNING: numba compiled {name} while the loop ran "
                                                "(a code path the warm-up missed)"))


def rt_main(cfg, shared: shm.Shared, hal_name: str, hal_options: dict, virtual: bool, parent_pid: int,
            scheme: str = "best", null_offset_v=None, dead_band=None, hal_cfg=None) -> None:
    """Entry point of the loop process (forked by the API process before it opens any socket). ``cfg`` has
    the identified values applied (controller, checks); ``hal_cfg`` is the configuration as read, which the
    HAL is made from (default ``cfg``): a simulated rig draws its plant around the nominal values, and an
    identification must not move the plant it measured."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the API side decides
    stop = {"flag": False}

    def on_term(signum, frame):
        stop["flag"] = True
        shared.ctl[shm.CTL_STOP] = 1

    signal.signal(signal.SIGTERM, on_term)
    linux.set_parent_death_signal(signal.SIGTERM)
    if os.getppid() != parent_pid:  # the API process died before prctl took effect
        return
    shared.ctl[shm.CTL_RT_PID] = os.getpid()
    hal = None
    try:
        from pneu.hal import make_backend
        from pneu.kinematics import DeltaKinematics

        kin = DeltaKinematics.from_config(cfg)
        hal = make_backend(hal_name, hal_cfg if hal_cfg is not None else cfg, **hal_options)
        hal.start()
        controller, ctrl_name = make_controller(cfg, kin, scheme)
        if null_offset_v is not None and hasattr(controller, "null_offset_v"):
            controller.null_offset_v[:] = null_offset_v  # identified (pneu.identified), else zeros
        if dead_band is not None and hasattr(controller, "dead_band"):
            controller.dead_band[:] = dead_band
        loop = RtLoop(cfg, kin, shared, hal, controller, virtual)
        if not virtual:
            _realtime_setup(cfg, shared)
        _warm_up(cfg, hal, controller, loop, virtual)
        # keep the collector out of the loop: collected only while nothing moves (RtLoop.run)
        gc.collect()
        gc.disable()
        gc.freeze()
        log(f"running: period {cfg.control.period_s * 1e3:g} ms, {'virtual' if virtual else 'real-time'} clock, "
            f"hal {hal_name}, controller {ctrl_name}")
        loop.run()
    except BaseException as exc:  # crash path: outputs safe first, then report
        if hal is not None:
            try:
                hal.safe()
            except Exception:
                pass
        shared.status[_ST["state"]] = State.FAULT
        shared.status[_ST["fault_code"]] = Fault.INTERNAL
        from pneu.hal.base import HalFault
        if isinstance(exc, HalFault):  # a card that does not answer, a refused open: the rig's state, one line
            log(f"FAULT: {exc}")
        else:
            log(f"loop crashed: {type(exc).__name__}: {exc}")
            import traceback
            traceback.print_exc(file=sys.stderr)
    finally:
        if hal is not None:
            try:
                hal.close()  # centres the valves and switches the extruder off
            except Exception as exc:
                log(f"close failed: {exc}")
        shared.ctl[shm.CTL_RT_RUNNING] = 0
        if os.getppid() != parent_pid:
            shared.status[_ST["fault_code"]] = Fault.API_DIED

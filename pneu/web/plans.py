"""Planning uploads on the web server: the planner runs in a worker process (never in the server's event loop,
never in pneud), reporting its progress per layer; the result is a checked job ready to submit.

Accepted uploads (``pneuctl plan``'s inputs): STL meshes, G-code (.gcode/.gco/.g), points CSV, a job.json,
or a sample name. A job.json is validated (pneu.job) and checked against the rig, not re-planned.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import multiprocessing as mp
import shutil
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from pneu.errors import UserError
from pneu.planning.inputs import GCODE_SUFFIXES

SUFFIXES = (".stl", ".csv", ".json") + GCODE_SUFFIXES
OPTIMIZERS = ("best", "thesis")
PREVIEW_MAX_POINTS = 200_000  # a browser draws this many line vertices smoothly


@dataclass
class Plan:
    id: int
    name: str
    source: str                 # file name or sample:NAME
    options: dict
    state: str = "planning"     # planning, ready, failed, submitted
    stage: str = "loading"
    done: int = 0
    total: int = 0
    layer: int = 0
    layers: int = 0
    error: str | None = None
    created_s: float = field(default_factory=time.time)
    job_bytes: bytes | None = None
    stats: dict | None = None
    job_ids: list = field(default_factory=list)   # pneud job ids it was submitted as

    def public(self) -> dict:
        return {"id": self.id, "name": self.name, "source": self.source, "options": self.options,
                "state": self.state, "stage": self.stage, "done": self.done, "total": self.total,
                "layer": self.layer, "layers": self.layers, "error": self.error, "stats": self.stats,
                "job_ids": self.job_ids, "percent": round(100.0 * self.done / self.total, 1) if self.total else
                (100.0 if self.state == "ready" else 0.0)}


# ---------------------------------------------------------------------- worker process
_progress_queue = None


def _init_worker(queue, config_path) -> None:
    global _progress_queue, _config_path
    _progress_queue = queue
    _config_path = config_path


def _plan_in_worker(plan_id: int, ref: str, options: dict) -> tuple[str, object]:
    """('ok', (job bytes, stats)) or ('error', one line). Runs in the worker process."""
    from pneu import config
    from pneu import job as jobmod
    from pneu.kinematics import DeltaKinematics
    from pneu.planning import inputs

    def report(stage, done=0, total=0, layer=0, layers=0):
        _progress_queue.put((plan_id, stage, done, total, layer, layers))

    try:
        cfg = config.load(_config_path)
        kin = DeltaKinematics.from_config(cfg)
        report("loading")
        if not ref.startswith("sample:") and Path(ref).suffix.lower() == ".json":
            job = jobmod.load(ref, max_points=cfg.limits.max_job_points)
            jobmod.check_against_rig(job, kin, cfg.limits)
        else:
            job, _ = inputs.plan_input(ref, cfg, kin, options.get("layer_mm"), options.get("cell_mm"),
                                       options.get("optimizer", "best"), int(options.get("seed", 0)),
                                       progress=lambda d, t, k, n: report("planning", d, t, k, n))
        computed = job.compute_stats()
        all_stats = dict(job.stats)
        all_stats.update(computed)
        stats = {k: v for k, v in all_stats.items() if k in (
            "layers", "print_segments", "print_length_mm", "travel_moves", "travel_length_mm", "optimizer",
            "points", "cell_mm")}
        stats["points_total"] = job.point_count
        return "ok", (jobmod.dumps(job, computed).encode(), stats)
    except UserError as exc:
        return "error", str(exc)
    except ValueError as exc:  # kinematics.Unreachable and the like: a point the rig cannot reach
        return "error", f"{Path(ref).name}: {exc}"
    except Exception as exc:  # a planner bug must not look like the user's fault, nor kill the server
        traceback.print_exc()
        return "error", f"internal error while planning {Path(ref).name}: {type(exc).__name__}: {exc}"


# ---------------------------------------------------------------------- the server's side
class Planner:
    def __init__(self, config_path=None, keep: int = 50):
        self.config_path = config_path
        self.plans: dict[int, Plan] = {}
        self._ids = itertools.count(1)
        self.keep = keep
        self.dir = Path(tempfile.mkdtemp(prefix="pneu-web-"))
        ctx = mp.get_context("spawn")  # the server has threads and sockets: never fork it
        self.queue = ctx.Queue()
        self.pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_init_worker,
                                        initargs=(self.queue, config_path))
        self._progress_task = None

    def _drain(self) -> None:
        while True:
            try:
                plan_id, stage, done, total, layer, layers = self.queue.get_nowait()
            except Exception:
                return
            plan = self.plans.get(plan_id)
            if plan is not None and plan.state == "planning":
                plan.stage, plan.done, plan.total, plan.layer, plan.layers = stage, done, total, layer, layers

    async def _watch_progress(self) -> None:
        while True:
            self._drain()
            await asyncio.sleep(0.1)

    def new_plan(self, name: str, source: str, options: dict) -> Plan:
        plan = Plan(next(self._ids), name, source, options)
        self.plans[plan.id] = plan
        old = sorted(self.plans)[:-self.keep]
        for k in old:
            self.plans.pop(k, None)
        return plan

    def upload_path(self, plan: Plan, suffix: str) -> Path:
        d = self.dir / str(plan.id)
        d.mkdir(parents=True, exist_ok=True)
        return d / f"{Path(plan.name).stem or 'upload'}{suffix}"

    def start(self, plan: Plan, ref: str) -> asyncio.Future:
        if self._progress_task is None:
            self._progress_task = asyncio.ensure_future(self._watch_progress())
        fut = asyncio.wrap_future(self.pool.submit(_plan_in_worker, plan.id, ref, plan.options))

        def finished(f):
            self._drain()
            try:
                kind, value = f.result()
            except Exception as exc:  # the worker died (killed, out of memory)
                kind, value = "error", f"planning stopped: {type(exc).__name__}: {exc}"
            if kind == "ok":
                plan.job_bytes, plan.stats = value
                plan.state, plan.stage = "ready", "done"
                plan.done = plan.total = plan.total or 1
            else:
                plan.state, plan.error = "failed", value
            shutil.rmtree(self.dir / str(plan.id), ignore_errors=True)

        fut.add_done_callback(finished)
        return fut

    def preview(self, plan: Plan) -> dict:
        return preview_of(json.loads(plan.job_bytes))

    def close(self) -> None:
        if self._progress_task is not None:
            self._progress_task.cancel()
        self.pool.shutdown(wait=False, cancel_futures=True)
        shutil.rmtree(self.dir, ignore_errors=True)


def preview_of(doc: dict) -> dict:
    """A job's path for the page: per layer its z and segments ({kind, points}); uniformly thinned when
    the whole job has more than PREVIEW_MAX_POINTS points (every segment keeps its ends)."""
    total = sum(len(s["points"]) for layer in doc["layers"] for s in layer["segments"])
    step = max(1, -(-total // PREVIEW_MAX_POINTS))
    layers = []
    for layer in doc["layers"]:
        segs = []
        for s in layer["segments"]:
            pts = s["points"]
            if step > 1 and len(pts) > 2:
                pts = pts[::step] + ([pts[-1]] if (len(pts) - 1) % step else [])
            segs.append({"kind": s["kind"], "points": [[round(c, 3) for c in p] for p in pts]})
        layers.append({"z": layer["z"], "segments": segs})
    return {"name": doc.get("name", "job"), "layers": layers, "thinned_by": step, "points": total}

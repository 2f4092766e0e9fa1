"""The job queue and its journal (survives a crash and a restart; Moonraker users asked for this, #381).

Layout under the state directory::

    journal.json          {"format": "pneu-journal", "version": 1, "next_id": N, "jobs": [record, ...]}
    jobs/<id>.json        the validated job as submitted (pneu.job format), written atomically
    telemetry/<id>.tel    full-rate samples of the job's run (pneu.daemon.telemetry)
    telemetry/<id>.trip.json  the trip snapshot of a job a fault ended (pneu.rt.snapshot), written once

Every change of a record's state and every layer or segment change of the running job rewrites the
journal atomically: write a temporary file, fsync it, rename it over the old one, fsync the directory.
A crash therefore leaves either the old or the new journal, never a torn one. On start-up, records that
were ``running``/``paused``/``preparing`` become ``interrupted`` with the layer they were on, and
``resume_job`` queues the rest of the job from that layer (after homing, like any job).
"""

from __future__ import annotations

import enum
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pneu.fsutil import atomic_write

FORMAT = "pneu-journal"
VERSION = 1
KEEP_FINISHED = 200
# trip snapshots (~50 kB of JSON each) kept whole in the journal, newest first; older records keep the fault
# and the file name (the journal is rewritten at every layer change, so it stays small)
KEEP_TRIPS = 20


class JobState(enum.StrEnum):
    """A job record's state; the value is what the journal and the protocol carry."""

    VALIDATING = "validating"    # the preparation process is checking it (the submit reply waits)
    PREPARING = "preparing"      # valid; its path is being built
    QUEUED = "queued"            # path ready; starts when the rig is homed and idle
    RUNNING = "running"
    PAUSED = "paused"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"
    INTERRUPTED = "interrupted"  # the daemon stopped while it ran or waited; resume_job continues it
    CANCELLED = "cancelled"


WAITING = frozenset({JobState.VALIDATING, JobState.PREPARING, JobState.QUEUED})
ACTIVE = WAITING | {JobState.RUNNING, JobState.PAUSED}
# what a restart cannot continue: a queued job's prepared path lived in the old process, so it is
# interrupted too (left queued it would never start and would hold every job behind it)
UNFINISHED = ACTIVE
RESUMABLE = frozenset({JobState.INTERRUPTED, JobState.FAILED, JobState.ABORTED})


@dataclass
class JobRecord:
    id: int
    name: str
    state: JobState = JobState.VALIDATING
    submitted_utc: float = 0.0
    started_utc: float | None = None
    finished_utc: float | None = None
    points: int = 0
    layers: int = 0
    start_layer: int = 1        # 1-based first layer of this run (resumed runs start later)
    layer: int = 0              # 1-based layer being printed (0 = not started)
    segment: int = 0
    percent: float = 0.0
    duration_s: float = 0.0     # planned, at override 1
    speed_scale: float = 1.0
    message: str = ""
    resumed_from: int | None = None
    telemetry: str | None = None
    summary: dict = field(default_factory=dict)
    trip: dict | None = None    # the fault's snapshot (pneu.rt.snapshot) with "file", where it is kept whole

    def public(self) -> dict:
        return asdict(self)


def atomic_write_json(path: Path, doc) -> None:
    atomic_write(path, json.dumps(doc, separators=(",", ":")))


class JobQueue:
    def __init__(self, state_dir: Path):
        self.dir = Path(state_dir)
        self.journal_path = self.dir / "journal.json"
        self.jobs_dir = self.dir / "jobs"
        self.tel_dir = self.dir / "telemetry"
        for d in (self.dir, self.jobs_dir, self.tel_dir):
            d.mkdir(parents=True, exist_ok=True)
        self.records: list[JobRecord] = []
        self.next_id = 1
        self.writes = 0
        self._load()

    # ------------------------------------------------------------------ journal
    def _load(self) -> None:
        if not self.journal_path.exists():
            return
        try:
            doc = json.loads(self.journal_path.read_text())
        except (OSError, json.JSONDecodeError):
            # the atomic rename never leaves a torn file; an unreadable one is kept for inspection
            self.journal_path.rename(self.journal_path.with_suffix(f".corrupt-{int(time.time())}"))
            ids = [int(f.stem) for f in self.jobs_dir.glob("*.json") if f.stem.isdigit()]
            self.next_id = max(ids, default=0) + 1
            return
        if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != VERSION:
            # another version's (or another program's) journal: kept beside, never overwritten; new ids
            # start after every stored job file so none of its jobs' files is reused
            kind = doc.get("version", "unknown") if isinstance(doc, dict) else "unknown"
            self.journal_path.rename(self.journal_path.with_suffix(f".v{kind}-{int(time.time())}"))
            ids = [int(f.stem) for f in self.jobs_dir.glob("*.json") if f.stem.isdigit()]
            self.next_id = max(ids, default=0) + 1
            self.save()
            return
        self.next_id = int(doc.get("next_id", 1))
        known = JobRecord.__dataclass_fields__
        for r in doc.get("jobs", []):
            rec = JobRecord(**{k: v for k, v in r.items() if k in known})
            rec.state = JobState(rec.state)
            if rec.state in UNFINISHED:
                rec.state = JobState.INTERRUPTED
                where = f"at layer {rec.layer} of {rec.layers}" if rec.layer else "before it started"
                rec.message = (f"interrupted {where} (daemon stopped); resume with: pneuctl jobs --resume {rec.id}")
            self.records.append(rec)
        self.save()

    def save(self) -> None:
        finished = [r for r in self.records if r.state not in ACTIVE and r.state != JobState.INTERRUPTED]
        if len(finished) > KEEP_FINISHED:
            drop = {r.id for r in finished[:len(finished) - KEEP_FINISHED]}
            self.records = [r for r in self.records if r.id not in drop]
        tripped = [r for r in self.records if r.trip and "columns" in r.trip]
        for r in tripped[:max(0, len(tripped) - KEEP_TRIPS)]:
            r.trip = {k: v for k, v in r.trip.items() if k != "columns"}  # whole in r.trip["file"]
        atomic_write_json(self.journal_path, {"format": FORMAT, "version": VERSION, "next_id": self.next_id,
                                              "jobs": [r.public() for r in self.records]})
        self.writes += 1

    # ------------------------------------------------------------------ records
    def new(self, name: str) -> JobRecord:
        rec = JobRecord(id=self.next_id, name=name, submitted_utc=time.time())
        self.next_id += 1
        self.records.append(rec)
        self.save()
        return rec

    def get(self, job_id: int) -> JobRecord | None:
        for r in self.records:
            if r.id == job_id:
                return r
        return None

    def update(self, rec: JobRecord, **fields) -> None:
        for k, v in fields.items():
            setattr(rec, k, v)
        self.save()

    def next_queued(self) -> JobRecord | None:
        for r in self.records:
            if r.state == JobState.QUEUED:
                return r
        return None

    def move_waiting(self, rec: JobRecord, position: int) -> int:
        """Make ``rec`` (a waiting job) the ``position``-th (1-based, clamped) of the waiting jobs: jobs start
        in record order (:meth:`next_queued`). Returns the position it got."""
        waiting = [r for r in self.records if r.state in WAITING and r is not rec]
        position = max(1, min(position, len(waiting) + 1))
        self.records.remove(rec)
        if position <= len(waiting):
            self.records.insert(self.records.index(waiting[position - 1]), rec)
        else:
            self.records.insert(self.records.index(waiting[-1]) + 1 if waiting else len(self.records), rec)
        self.save()
        return position

    def job_file(self, job_id: int) -> Path:
        return self.jobs_dir / f"{job_id}.json"

    def telemetry_file(self, job_id: int) -> Path:
        return self.tel_dir / f"{job_id}.tel"

    def trip_file(self, job_id: int) -> Path:
        return self.tel_dir / f"{job_id}.trip.json"

    def store_trip(self, rec: JobRecord, trip: dict) -> None:
        """Keep a fault's snapshot: whole in its own file (atomically, once) and in the record."""
        path = self.trip_file(rec.id)
        trip = dict(trip, file=str(path))
        atomic_write_json(path, trip)
        rec.trip = trip

    def listing(self) -> list[dict]:
        return [r.public() for r in self.records]

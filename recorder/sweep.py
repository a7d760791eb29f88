"""Many sessions: scenes × variants × repeats, on a local process pool or on Ray.

A sweep is a folder: ``manifest.json`` lists every job, and each job leaves one log
named after its scene, variant, mode, repeat and seed.  It is resumable: a job whose
log exists and is complete is skipped; anything else is run again.  A log is written
under a hidden temporary name and renamed when complete, so a log under its final
name is always whole.  Each attempt runs ``vslam-record session`` in a fresh process,
so a crash (even a segfault) costs one attempt, not the sweep.

The job function :func:`run_job` is the same for both backends; on Ray it is the
body of a remote task, and the output folder must then be storage that every node
mounts at the same path (NFS, a cluster file system).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from replay.errors import VslamError

MANIFEST = "manifest.json"


class SweepError(VslamError):
    """A sweep cannot be set up (bad suite, variant, folder or backend)."""


@dataclass(frozen=True)
class Job:
    """One session of a sweep."""

    scene: str
    variant: str
    mode: str
    repeat: int
    seed: int
    duration: float
    overrides: tuple[str, ...] = ()
    depth_model: str | None = None

    @property
    def name(self) -> str:
        """File name: scene, variant, mode, repeat and seed, e.g. ``bench31-03_orient_rgbd_r0_s0.mcap``."""
        scene = self.scene.replace("/", "-").replace(":", "-")
        return f"{scene}_{self.variant}_{self.mode}_r{self.repeat}_s{self.seed}.mcap"


@dataclass
class JobResult:
    """How a job ended: ``done``, ``skipped``, ``failed`` (with the last error) or
    ``interrupted`` (Ctrl-C; recorded again by the next run)."""

    name: str
    status: str
    attempts: int = 0
    error: str = ""
    summary: str = ""


@dataclass
class SweepResult:
    results: list[JobResult] = field(default_factory=list)
    interrupted: bool = False   # Ctrl-C: the jobs not in results did not run

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)


def make_jobs(scenes: Iterable[str], variants: Iterable[str], repeats: int, mode: str = "rgbd",
              duration: float = 240.0, seed0: int = 0, overrides: Iterable[str] = (),
              depth_model: str | None = None) -> list[Job]:
    """The jobs of a sweep, in a fixed order (scene, variant, repeat); repeat r has seed ``seed0 + r``."""
    from recorder.config import VARIANTS
    variants = list(variants)
    for v in variants:
        if v not in VARIANTS:
            raise SweepError(f"unknown variant {v!r}: valid variants: {', '.join(VARIANTS)}")
    if repeats < 1:
        raise SweepError(f"--repeats must be at least 1, got {repeats}")
    if mode == "mono" and not depth_model:
        raise SweepError("--mode mono needs --depth-model CKPT")
    return [Job(scene=s, variant=v, mode=mode, repeat=r, seed=seed0 + r, duration=float(duration),
                overrides=tuple(overrides), depth_model=depth_model)
            for s in scenes for v in variants for r in range(repeats)]


def _settings(jobs: Iterable[Job]) -> list:
    return sorted({json.dumps([j.duration, j.mode, list(j.overrides), j.depth_model]) for j in jobs})


def write_manifest(out_dir: Path, jobs: list[Job], suite: str | None = None) -> list[Job]:
    """Write ``manifest.json`` atomically (same jobs → same bytes), merged with the jobs of an
    earlier compatible sweep in the same folder.

    Returns:
        Every job the folder's sweep holds (earlier ones first).

    Raises:
        SweepError: the folder holds a sweep of another suite or other settings.
    """
    path = out_dir / MANIFEST
    all_jobs = list(jobs)
    if path.exists():
        try:
            old = json.loads(path.read_text())
            old_jobs = [Job(scene=j["scene"], variant=j["variant"], mode=j["mode"], repeat=int(j["repeat"]),
                            seed=int(j["seed"]), duration=float(j["duration"]), overrides=tuple(j["overrides"]),
                            depth_model=j.get("depth_model")) for j in old["jobs"]]
        except (ValueError, KeyError, TypeError) as err:
            raise SweepError(f"{path} is not a sweep manifest: use another output folder") from err
        if old.get("suite") != suite:
            raise SweepError(f"{out_dir} holds a sweep of suite {old.get('suite')!r}, not {suite!r}: "
                             "use another output folder")
        if _settings(old_jobs) != _settings(jobs):
            raise SweepError(f"{out_dir} holds a sweep with other settings (duration, mode, overrides or "
                             f"depth model: {', '.join(_settings(old_jobs))}): use another output folder")
        names = {j.name for j in jobs}
        all_jobs = [j for j in old_jobs if j.name not in names] + list(jobs)
    data = {"format": 1, "suite": suite,
            "jobs": [dict(asdict(j), name=j.name, overrides=list(j.overrides)) for j in all_jobs]}
    tmp = out_dir / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return all_jobs


def _read_complete(path: Path, read):
    """``read(log)`` of the log at ``path`` if it exists and has its summary (a finished
    recording); None otherwise (missing, torn or unreadable), the log opened once."""
    if not path.is_file():
        return None
    import warnings

    from replay.log import LogReader
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with LogReader(path, warn=False) as log:
                return read(log) if log.complete else None
    except VslamError:
        return None


def is_complete(path: Path) -> bool:
    """Whether a log exists and has its summary (a finished recording)."""
    return _read_complete(path, lambda log: True) is not None


def _experiment(toml_text: str | None) -> dict:
    """A recorded configuration flattened (``section.key`` → value), less the keys that are not the
    experiment (variant, mode, ...: :data:`replay.recorded.NOT_EXPERIMENT`), as ``eval`` compares it."""
    from replay.recorded import NOT_EXPERIMENT, flat_config
    return {k: v for k, v in flat_config(toml_text).items() if k not in NOT_EXPERIMENT}


def job_config(job: Job) -> dict:
    """The configuration a job's session records, as :func:`_experiment` gives it."""
    from recorder.config import config_to_toml, make_config
    cfg = make_config(job.variant, [*job.overrides, f"recorder.duration={job.duration!r}",
                                    f"recorder.mode={job.mode}"])
    return _experiment(config_to_toml(cfg))


def _recorded_config(path: Path) -> str | None:
    """The config record of a complete log (``""`` where it has none); None where there is no
    complete log (opened once: :func:`is_complete`'s test and the metadata read together)."""
    return _read_complete(path, lambda log: log.metadata().get("config", {}).get("toml") or "")


def check_resumable(jobs: list[Job], out_dir: Path) -> None:
    """Refuse to resume a sweep whose complete logs were recorded with another configuration
    than this code records for their jobs (a key added, removed or given another default since):
    ``vslam-replay eval`` reports such logs as another experiment, named by those keys, so a
    sweep that went on would end as two half experiments.

    Raises:
        SweepError: naming how many logs differ, in which keys, and one of them.
    """
    expected: dict[tuple, dict] = {}
    differ: list[str] = []
    keys: set[str] = set()
    for job in jobs:
        diff = config_differs(out_dir / job.name, job, expected)
        if diff:
            differ.append(job.name)
            keys |= diff
    if differ:
        shown = sorted(keys)
        more = f" and {len(shown) - 6} more" if len(shown) > 6 else ""
        verb = "differs" if len(shown) == 1 else "differ"
        raise SweepError(
            f"{out_dir}: {len(differ)} of its complete logs (e.g. {differ[0]}) were recorded with another "
            f"configuration than this code records for their jobs ({', '.join(shown[:6])}{more} {verb}); "
            "eval would report them as another experiment. Record into another folder, or pass "
            "--allow-mixed to resume anyway")


_MISSING = object()


def config_differs(path: Path, job: Job, cache: dict | None = None) -> set[str] | None:
    """The configuration keys in which the complete log at ``path`` differs from what this code
    records for ``job`` (empty: the same experiment); None where there is no complete log.

    Args:
        path: the log.
        job: the job it should be the session of.
        cache: expected configurations by (variant, mode, duration, overrides), filled as needed.
    """
    text = _recorded_config(path)
    if text is None:
        return None
    rec = _experiment(text)
    key = (job.variant, job.mode, job.duration, job.overrides)
    cache = {} if cache is None else cache
    if key not in cache:
        cache[key] = job_config(job)
    want = cache[key]
    return {k for k in rec.keys() | want.keys() if rec.get(k, _MISSING) != want.get(k, _MISSING)}


class Stop:
    """Ctrl-C on a local sweep: no job starts after it, and the sessions running get SIGINT
    (each finishes its file at the tick it is in) and are not retried."""

    def __init__(self) -> None:
        import threading
        self.event = threading.Event()
        self._lock = threading.Lock()
        self._running: set[subprocess.Popen] = set()

    def start(self, argv: list[str]) -> subprocess.Popen | None:
        with self._lock:
            if self.event.is_set():
                return None
            # its own process group: a terminal's Ctrl-C reaches the sweep only, which then
            # stops each session once, here
            proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
            self._running.add(proc)
            return proc

    def finished(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._running.discard(proc)

    def set(self) -> None:
        import signal
        with self._lock:
            self.event.set()
            for proc in self._running:
                try:
                    proc.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass


def _log_revision(path: Path) -> str | None:
    """The code revision a complete log says it was recorded at (None where it names none)."""
    from replay.log.metadata import REVISION, VERSIONS
    return _read_complete(path, lambda log: (log.metadata().get(VERSIONS) or {}).get(REVISION))


def run_job(job: Job, out_dir: str, retries: int = 2, timeout_s: float | None = None,
            stop: Stop | None = None, revision: str | None = None) -> JobResult:
    """Run one job (skipping it if its complete log exists), retrying a crash ``retries`` times.

    This is the job function of both backends; ``stop`` (local backend) ends it early on Ctrl-C,
    as ``interrupted``, without a retry and without keeping the session's unfinished log.

    ``revision`` is the code revision the sweep started at (``replay.log.metadata.code_revision``;
    None: not checked).  Each session is a fresh process that imports the checkout as it is when
    it starts, so a checkout changed during a sweep (a commit, a checkout, a first edit) would
    record the rest of the sweep with other code under the same names and labels.  A job whose
    checkout no longer is at ``revision`` when it would start, or whose log names another
    revision, fails with that said and keeps no log; the sweep run again resumes with the code as
    it is then (and refuses logs of another configuration, :func:`check_resumable`).  Further
    edits to a checkout that was already modified when the sweep started are not seen: the
    revision of both is ``<sha>-dirty``.
    """
    out = Path(out_dir)
    final = out / job.name
    if is_complete(final):
        return JobResult(job.name, "skipped")
    if revision is not None:
        from replay.log.metadata import code_revision
        now = code_revision()
        if now != revision:
            return JobResult(job.name, "failed", 0, error=f"the checkout changed under the sweep: it started at "
                             f"{revision}, the code is now at {now}; not started (run the sweep again)")
    stop = stop or Stop()
    tmp = out / f".{job.name}.partial"
    argv = [sys.executable, "-m", "recorder.cli", "session", "--scene", job.scene, "--variant", job.variant,
            "--mode", job.mode, "--duration", repr(job.duration), "--seed", str(job.seed), "-o", str(tmp),
            "--force", "-q"]
    if job.depth_model:
        argv += ["--depth-model", job.depth_model]
    for o in job.overrides:
        argv += ["--set", o]
    error = ""
    attempt = 0
    for attempt in range(1, retries + 2):
        proc = stop.start(argv)
        if proc is None:
            break
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            error = f"timed out after {timeout_s:g} s"
            continue
        finally:
            stop.finished(proc)
        if stop.event.is_set():
            break
        if proc.returncode == 0 and is_complete(tmp):
            rec = _log_revision(tmp) if revision is not None else None
            if rec is not None and rec != revision:
                tmp.unlink(missing_ok=True)
                return JobResult(job.name, "failed", attempt, error=f"the checkout changed under the sweep: "
                                 f"it started at {revision}, this session ran at {rec}; its log is not kept "
                                 "(run the sweep again)")
            os.replace(tmp, final)
            lines = stdout.strip().splitlines()
            return JobResult(job.name, "done", attempt, summary=lines[0] if lines else "")
        err_lines = stderr.strip().splitlines()
        error = err_lines[-1] if err_lines else f"exit code {proc.returncode}"
        if proc.returncode == 2:  # a user error (bad scene, bad parameter): retrying cannot help
            break
    # the session's own unfinished files; the next run of the sweep records the job again
    tmp.unlink(missing_ok=True)
    from recorder.session import partial_path
    partial_path(tmp).unlink(missing_ok=True)
    if stop.event.is_set():
        return JobResult(job.name, "interrupted", attempt)
    return JobResult(job.name, "failed", attempt, error=error)


def run_sweep(jobs: list[Job], out_dir: str | Path, *, workers: int = 1, backend: str = "local",
              address: str | None = None, retries: int = 2, timeout_s: float | None = None,
              progress: bool = True, on_result: Callable[[JobResult], None] | None = None,
              suite: str | None = None, allow_mixed: bool = False) -> SweepResult:
    """Run every job of a sweep; return how each ended.

    Raises:
        SweepError: an unknown backend, Ray asked for but not installed, or (unless
            ``allow_mixed``) complete logs of another configuration in the folder
            (:func:`check_resumable`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not allow_mixed:
        check_resumable(jobs, out)
    write_manifest(out, jobs, suite)
    from replay.log.metadata import code_revision
    revision = code_revision()   # every job must run this code (run_job)
    from tqdm import tqdm
    bar = tqdm(total=len(jobs), unit="job", desc="sweep", disable=None if progress else True)
    result = SweepResult()

    def done(r: JobResult) -> None:
        result.results.append(r)
        bar.update(1)
        bar.set_postfix(done=result.count("done"), skipped=result.count("skipped"), failed=result.count("failed"))
        if on_result:
            on_result(r)

    try:
        if backend == "local":
            from concurrent.futures import ThreadPoolExecutor, as_completed
            # threads suffice: every attempt is its own process
            stop = Stop()
            pool = ThreadPoolExecutor(max_workers=max(1, workers))
            try:
                futures = [pool.submit(run_job, j, str(out), retries, timeout_s, stop, revision) for j in jobs]
                for f in as_completed(futures):
                    done(f.result())
            except KeyboardInterrupt:
                stop.set()
                pool.shutdown(wait=True, cancel_futures=True)
                for f in futures:
                    if f.done() and not f.cancelled() and f.result().name not in {r.name for r in result.results}:
                        done(f.result())
                result.interrupted = True
            finally:
                pool.shutdown(wait=True)
        elif backend == "ray":
            _run_ray(jobs, out, workers, address, retries, timeout_s, done, revision)
        else:
            raise SweepError(f"unknown backend {backend!r}: valid backends: local, ray")
    finally:
        bar.close()
    order = {j.name: i for i, j in enumerate(jobs)}
    result.results.sort(key=lambda r: order.get(r.name, 0))
    return result


def _run_ray(jobs, out: Path, workers: int, address: str | None, retries: int, timeout_s, done,
             revision: str | None = None) -> None:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError as err:
        raise SweepError("the ray backend needs Ray: pip install 'vslam-explore[ray]'") from err
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_job)
        # ray's overloads of remote() type run_job by its two required parameters alone
        pending = [task.remote(j, str(out.resolve()), retries, timeout_s, None, revision)  # type: ignore[call-arg]
                   for j in jobs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                done(ray.get(ref))
    finally:
        if started:
            ray.shutdown()

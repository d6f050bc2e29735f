"""One checkpoint = one consistent snapshot of a run, written atomically and verified on load.

A snapshot holds everything a resumed run needs to continue as if it had not stopped: the models,
optimizers and temperatures (anything with ``state_dict``), the replay buffer, the counters, the
random-number generators (torch, numpy, python ``random``, and those of the envs that
:class:`EnvRNG` tracks) and the logger position (bytes and rows written to each CSV file).

Layout of a run directory::

    checkpoint.json            the manifest: the commit point of the current snapshot
    snapshots/000003/state.pt  models, optimizers, counters, RNG states (torch.save)
    snapshots/000003/replay_buffer/...   ReplayBuffer.dumps
    checkpoint.pt              a hard link to (or copy of) the current state.pt, for torch.load

:func:`write_snapshot` writes a new ``snapshots/<sequence>/`` directory, hashes (sha256) and syncs
each of its files, then replaces ``checkpoint.json`` with ``os.replace``; only after that commit
are the older snapshot directories removed. A kill at any point therefore leaves either the
previous snapshot or the new one, never a mix. :func:`read_snapshot` checks every file against the
manifest (size, then sha256) *before* anything is loaded and raises :class:`CheckpointError`
naming the file otherwise.

:func:`compare_configs` decides what a resumed run may change: the fields of
:data:`MAY_CHANGE_ON_RESUME` (budget, frame target, logging, evaluation cadence, ...) are applied;
any other difference raises a ``ValueError`` listing each field, saved vs. new.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import random
import shutil
import signal
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import TensorSpec

__all__ = [
    "MANIFEST",
    "MAY_CHANGE_ON_RESUME",
    "CheckpointError",
    "EnvRNG",
    "Snapshot",
    "compare_configs",
    "csv_positions",
    "get_rng_state",
    "kill_point",
    "read_snapshot",
    "set_rng_state",
    "truncate_csvs",
    "write_snapshot",
]

#: The manifest's file name in the run directory; replacing it commits a snapshot.
MANIFEST = "checkpoint.json"
FORMAT = "torchrl_raps.checkpoint/1"
SNAPSHOTS = "snapshots"
STATE = "state.pt"
BUFFER = "replay_buffer"

#: Config fields a resumed run may change: they are applied, and recorded in ``resumes.jsonl`` and
#: under ``"overrides"`` in ``config.json``. Any other field (task, suite, action space, loss,
#: sizes, learning rates, seeds, semantics, ...) changes the run: resuming with it raises.
MAY_CHANGE_ON_RESUME = frozenset(
    {
        "budget_minutes",  # wall-clock cap of the whole run (a larger one continues it)
        "total_frames",  # where the run ends
        "eval_every",
        "eval_episodes",  # evaluation cadence and size
        "video",
        "video_size",  # evaluation videos
        "logger",  # csv / tensorboard / wandb / none
        "progress",
        "progress_position",  # the progress bar
        "save_buffer",  # whether later snapshots hold the replay buffer
        "run_dir",  # the run directory may have been moved
        "resume",  # False when the run started, True now
        "overwrite",  # True when the run started over an earlier one, False now (never both)
        "device",  # Dreamer's learner device: a run may move between machines
    }
)


class CheckpointError(RuntimeError):
    """A snapshot that cannot be loaded consistently: a missing, truncated or corrupted file."""


# ---------------------------------------------------------------------- test hook
_KILL_ENV = "TORCHRL_RAPS_TEST_KILL"
_kill_counts: dict[str, int] = {}


def kill_point(name: str) -> None:
    """A point where tests may kill this process: ``TORCHRL_RAPS_TEST_KILL=<name>[@<n>]``.

    The process SIGKILLs itself the ``n``-th time (default 1) it reaches ``name``. Points:
    ``env:step`` (each step of an env that :class:`EnvRNG` tracks: mid-collection), ``counters``
    (each :meth:`RunLog.log_counters`, i.e. each batch), ``save:begin`` (after the evaluation row,
    before the snapshot), ``save:state`` (``state.pt`` written), ``save:buffer``
    (replay buffer written, manifest not yet), ``save:commit`` (manifest replaced, old snapshot not
    yet removed). Without the variable (every run but the tests') this does nothing.
    """
    spec = os.environ.get(_KILL_ENV)
    if not spec:
        return
    point, _, nth = spec.partition("@")
    if point != name:
        return
    _kill_counts[name] = _kill_counts.get(name, 0) + 1
    if _kill_counts[name] == int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


# ---------------------------------------------------------------------- config comparison
def _jsonable(config: dict) -> dict:
    return json.loads(json.dumps(config, default=str))


def compare_configs(
    saved: dict, new: dict, may_change: frozenset[str] = MAY_CHANGE_ON_RESUME, *, context: str = ""
) -> dict[str, dict]:
    """The fields a resumed run changes, ``{field: {"saved": ..., "new": ...}}``.

    Both are compared as ``config.json`` stores them (``dataclasses.asdict`` through JSON);
    ``context`` (the run directory) goes into the error message.

    Raises:
        ValueError: some changed field is not in ``may_change``; the message lists each of them,
            saved vs. new, and the fields that may change.
    """
    saved, new = _jsonable(saved), _jsonable(new)
    missing = object()
    changed = {
        k: {"saved": saved.get(k, missing), "new": new.get(k, missing)}
        for k in sorted(set(saved) | set(new))
        if saved.get(k, missing) != new.get(k, missing)
    }
    refused = {k: v for k, v in changed.items() if k not in may_change}
    if refused:

        def show(value):
            return "(absent)" if value is missing else repr(value)

        lines = "\n".join(
            f"  {k}: saved {show(v['saved'])}, new {show(v['new'])}" for k, v in refused.items()
        )
        raise ValueError(
            f"cannot resume{' ' + context if context else ''}: the new config changes "
            f"{len(refused)} field(s) that define the run:\n{lines}\n"
            "Resume with the saved values, or start a new run (another run_dir). Fields that may "
            "change "
            f"on resume: {', '.join(sorted(may_change))}."
        )
    return {
        k: {side: None if value is missing else value for side, value in v.items()}
        for k, v in changed.items()
    }


# ---------------------------------------------------------------------- random-number generators
_GENERATORS = (np.random.Generator, np.random.RandomState, random.Random, torch.Generator)
_LEAVES = (torch.Tensor, np.ndarray, str, bytes, int, float, bool, type(None), type)


def _generator_state(g) -> Any:
    if isinstance(g, np.random.Generator):
        return g.bit_generator.state
    if isinstance(g, np.random.RandomState):
        return g.get_state()
    if isinstance(g, random.Random):
        return g.getstate()
    return g.get_state()


def _set_generator_state(g, state) -> None:
    if isinstance(g, np.random.Generator):
        g.bit_generator.state = state
    elif isinstance(g, np.random.RandomState):
        g.set_state(state)
    elif isinstance(g, random.Random):
        g.setstate(state)
    else:
        g.set_state(state)


def find_generators(root: Any, depth: int = 4) -> dict[str, Any]:
    """The random-number generators reachable from ``root``'s attributes, by dotted path.

    Walks instance attributes, dict values and list items up to ``depth`` levels (tensors, arrays
    and specs are skipped); finds numpy ``Generator``/``RandomState``, ``random.Random`` and
    ``torch.Generator`` objects, e.g. ``base_env._rng`` (the toy robot) or
    ``base_env.sim._np_random`` (Metaworld's gymnasium env).
    """
    found: dict[str, Any] = {}
    seen: set[int] = set()

    def walk(obj, path: str, level: int) -> None:
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if isinstance(obj, _GENERATORS):
            found.setdefault(path, obj)
            return
        if (
            level >= depth
            or isinstance(obj, (*_LEAVES, TensorDictBase, TensorSpec))
            or callable(obj)
            and not hasattr(obj, "__dict__")
        ):
            return
        if isinstance(obj, dict):
            items = [(str(k), v) for k, v in obj.items()]
        elif isinstance(obj, (list, tuple)):
            items = [(str(i), v) for i, v in enumerate(obj)]
        elif hasattr(obj, "__dict__") and not isinstance(obj, type(os)):
            items = list(vars(obj).items())
        else:
            return
        for key, value in items:
            walk(value, f"{path}.{key}" if path else key, level + 1)

    walk(root, "", 0)
    return found


class EnvRNG:
    """Tracks the random-number generators of an env, so that a snapshot can hold them.

    It wraps the env's ``_reset`` and ``_step`` (instance attributes, nothing else changes) to keep
    the generators' state from just before the last reset, and a ``TransformedEnv``'s
    ``_make_output_spec`` so that the resets some transforms run to build their specs (TorchRL's
    ``PixelRenderTransform``, whenever the spec cache is rebuilt) leave the generators as they were.
    :meth:`state_dict` returns that state while an episode is in progress (a collector resets its
    env right after a ``done``, and a resumed run's new collector resets it again: restored to the
    state before that reset, it draws the same start), and the current state once the episode has
    ended (an evaluation env, or a ``rollout`` that stopped at ``done``: the next reset draws what
    it would have drawn).

    An episode interrupted mid-way is restarted from its start on resume, so a run resumed from a
    snapshot taken mid-episode is not bit-identical to an uninterrupted one; envs in other
    processes (``MultiSyncCollector`` workers) are not reached.
    """

    def __init__(self, env) -> None:
        self.env = env
        self.generators = find_generators(env)
        self._at_reset: dict[str, Any] | None = None
        self._in_episode = False
        reset, step = env._reset, env._step

        def _reset(*args, **kwargs):
            self._at_reset = self._states()
            self._in_episode = True
            return reset(*args, **kwargs)

        def _step(*args, **kwargs):
            out = step(*args, **kwargs)
            kill_point("env:step")
            done = out.get("done", None)
            if done is not None and bool(done.any()):
                self._in_episode = False
            return out

        # set on the instance itself (not forwarded by a TransformedEnv's __setattr__)
        object.__setattr__(env, "_reset", _reset)
        object.__setattr__(env, "_step", _step)
        make_spec = getattr(env, "_make_output_spec", None)
        if make_spec is not None:  # a TransformedEnv

            def _make_output_spec(*args, **kwargs):
                # TorchRL's PixelRenderTransform, e.g., resets the env to build its spec, lazily
                # (when a spec is first read after a cache reset): that draw must not shift the
                # env's stream
                saved, at_reset, in_episode = self._states(), self._at_reset, self._in_episode
                try:
                    return make_spec(*args, **kwargs)
                finally:
                    self._load(saved)
                    self._at_reset, self._in_episode = at_reset, in_episode

            object.__setattr__(env, "_make_output_spec", _make_output_spec)

    def _states(self) -> dict[str, Any]:
        return {path: _generator_state(g) for path, g in self.generators.items()}

    def state_dict(self) -> dict[str, Any]:
        if self._in_episode and self._at_reset is not None:
            return {"generators": self._at_reset, "at": "episode start"}
        return {"generators": self._states(), "at": "now"}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        saved = state["generators"]
        if set(saved) != set(self.generators):
            warnings.warn(
                f"env generators differ from the snapshot's: saved {sorted(saved)}, found "
                f"{sorted(self.generators)}; "
                "restoring the common ones",
                stacklevel=2,
            )
        self._load(saved)
        self._at_reset, self._in_episode = None, False

    def _load(self, states: dict[str, Any]) -> None:
        for path, value in states.items():
            if path in self.generators:
                _set_generator_state(self.generators[path], value)


def get_rng_state(envs: dict[str, EnvRNG] | None = None) -> dict[str, Any]:
    """torch (CPU and, once initialized, CUDA), numpy's global, python ``random`` and the envs'."""
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    state["envs"] = {name: tracker.state_dict() for name, tracker in (envs or {}).items()}
    return state


def set_rng_state(state: dict[str, Any], envs: dict[str, EnvRNG] | None = None) -> None:
    """Restore what :func:`get_rng_state` returned (envs the snapshot lacks are left alone)."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    for name, tracker in (envs or {}).items():
        if name in state.get("envs", {}):
            tracker.load_state_dict(state["envs"][name])
        else:
            warnings.warn(f"the snapshot holds no RNG state for env {name!r}", stacklevel=2)


# ---------------------------------------------------------------------- CSV logger position
def _csv_files(run_dir: Path) -> list[Path]:
    """``evaluations.csv`` and the CSV logger's files (``logs/**/*.csv``)."""
    files = [run_dir / "evaluations.csv"] if (run_dir / "evaluations.csv").is_file() else []
    return files + sorted((run_dir / "logs").rglob("*.csv"))


def csv_positions(run_dir: str | Path) -> dict[str, dict[str, int]]:
    """``{relative path: {"bytes", "rows"}}`` of every CSV file of the run (``evaluations.csv``,
    the CSV logger's scalars): where the logs stand at a snapshot."""
    run_dir = Path(run_dir)
    positions = {}
    for path in _csv_files(run_dir):
        data = path.read_bytes()
        end = data.rfind(b"\n") + 1  # a line still being written is not part of the snapshot
        positions[path.relative_to(run_dir).as_posix()] = {
            "bytes": end,
            "rows": data[:end].count(b"\n"),
        }
    return positions


def truncate_csvs(run_dir: str | Path, positions: dict[str, dict[str, int]]) -> dict[str, int]:
    """Cut every CSV file back to its snapshot position; files the snapshot lacks are removed.

    Returns ``{relative path: rows removed}`` for the files that changed.
    """
    run_dir = Path(run_dir)
    removed = {}
    for path in _csv_files(run_dir):
        name = path.relative_to(run_dir).as_posix()
        data = path.read_bytes()
        keep = positions.get(name, {"bytes": 0, "rows": 0})
        if len(data) < keep["bytes"]:
            warnings.warn(
                f"{path} is shorter than at the snapshot ({len(data)} < {keep['bytes']} bytes)",
                stacklevel=2,
            )
            continue
        if len(data) > keep["bytes"]:
            removed[name] = data[keep["bytes"] :].count(b"\n") + (not data.endswith(b"\n"))
            if keep["bytes"]:
                with path.open("r+b") as f:
                    f.truncate(keep["bytes"])
            else:
                path.unlink()
    return removed


# ---------------------------------------------------------------------- snapshots
def _sha256(path: Path, sync: bool = False) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
        if sync:
            os.fsync(f.fileno())
    return digest.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_json_atomic(path: Path, payload: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w") as f:
        json.dump(payload, f, indent=2, default=str)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _link_or_copy(src: Path, dst: Path) -> None:
    """``dst`` becomes ``src``'s content, atomically (a hard link when the filesystem allows)."""
    tmp = dst.with_name(f".{dst.name}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def read_manifest(run_dir: str | Path) -> dict | None:
    """The committed manifest, or ``None`` when the run has no snapshot."""
    path = Path(run_dir) / MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CheckpointError(f"{path}: unreadable manifest ({error})") from error
    if manifest.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: unknown format {manifest.get('format')!r}, expected {FORMAT!r}"
        )
    return manifest


@dataclass
class Snapshot:
    """A verified snapshot: its manifest, its directory and its loaded ``state.pt``."""

    manifest: dict
    directory: Path
    state: dict

    @property
    def buffer_path(self) -> Path | None:
        path = self.directory / BUFFER
        return (
            path if any(name.startswith(BUFFER + "/") for name in self.manifest["files"]) else None
        )


def write_snapshot(
    run_dir: str | Path,
    state: dict[str, Any],
    *,
    replay_buffer=None,
    extra: dict[str, Any] | None = None,
    on_commit: Callable[[dict], None] | None = None,
) -> dict:
    """Write and commit a snapshot; returns its manifest.

    Args:
        run_dir: the run directory.
        state: what goes into ``state.pt`` (``torch.save``).
        replay_buffer: a TorchRL replay buffer, written with ``dumps``, or ``None``.
        extra: JSON-able entries of the manifest (counters, config, logger position, ...).
        on_commit: called with the manifest once it is committed, before old snapshots are removed.
    """
    run_dir = Path(run_dir)
    previous = read_manifest(run_dir) if (run_dir / MANIFEST).exists() else None
    sequence = (previous or {}).get("sequence", 0) + 1
    name = f"{SNAPSHOTS}/{sequence:06d}"
    directory = run_dir / name
    if directory.exists():  # left by a save that was killed before its commit
        shutil.rmtree(directory)
    directory.mkdir(parents=True)
    torch.save(state, directory / STATE)
    kill_point("save:state")
    if replay_buffer is not None:
        replay_buffer.dumps(directory / BUFFER)
    kill_point("save:buffer")
    files = {}
    for path in sorted(p for p in directory.rglob("*") if p.is_file()):
        files[path.relative_to(directory).as_posix()] = {
            "bytes": path.stat().st_size,
            "sha256": _sha256(path, sync=True),
        }
    for sub in sorted(
        {p.parent for p in directory.rglob("*")}, key=lambda p: len(p.parts), reverse=True
    ):
        _fsync_dir(sub)
    manifest = {
        "format": FORMAT,
        "sequence": sequence,
        "snapshot": name,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        **(extra or {}),
        "files": files,
    }
    _write_json_atomic(run_dir / MANIFEST, manifest)  # the commit
    kill_point("save:commit")
    if on_commit is not None:
        on_commit(manifest)
    for old in (run_dir / SNAPSHOTS).iterdir():
        if old != directory:
            shutil.rmtree(old, ignore_errors=True)
    return manifest


def verify_snapshot(run_dir: str | Path, manifest: dict) -> Path:
    """Check each file of the snapshot against the manifest; returns the snapshot directory.

    Raises:
        CheckpointError: naming the first file that is missing, truncated (size differs) or
            corrupted (sha256 differs).
    """
    directory = Path(run_dir) / manifest["snapshot"]
    for name, entry in manifest["files"].items():
        path = directory / name
        if not path.is_file():
            raise CheckpointError(
                f"snapshot file {path} is missing (listed in {Path(run_dir) / MANIFEST})"
            )
        size = path.stat().st_size
        if size != entry["bytes"]:
            raise CheckpointError(
                f"snapshot file {path} is truncated or overwritten: {size} bytes, the manifest "
                f"says {entry['bytes']}"
            )
        if _sha256(path) != entry["sha256"]:
            raise CheckpointError(
                f"snapshot file {path} is corrupted: its sha256 differs from the manifest's"
            )
    return directory


def read_snapshot(run_dir: str | Path, map_location: Any = None) -> Snapshot | None:
    """The committed snapshot, verified and with ``state.pt`` loaded; ``None`` when there is none.

    Raises:
        CheckpointError: a file is missing, truncated or corrupted (nothing has been loaded then),
            or the run has a ``checkpoint.pt`` but no manifest (a checkpoint of an older format).
    """
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    if manifest is None:
        if (run_dir / "checkpoint.pt").exists():
            raise CheckpointError(
                f"{run_dir / 'checkpoint.pt'} has no manifest ({MANIFEST}): a checkpoint of an "
                "older format, whose "
                "replay buffer and counters may not match; it cannot be resumed consistently"
            )
        return None
    directory = verify_snapshot(run_dir, manifest)
    state = torch.load(directory / STATE, map_location=map_location, weights_only=False)
    return Snapshot(manifest, directory, state)

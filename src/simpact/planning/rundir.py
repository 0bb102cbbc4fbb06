"""The run directory: everything a planning run does, written as it goes, and the journal that resumes it.

A run directory holds the observation, the perceived scene with every file it names (so it is self-contained),
one folder per VLM call and per rollout, the plan and the result (docs/planning.md, "Run directory"). Calls and
rollouts are keyed by hashes of what they depend on, so re-running a plan on the same directory resumes without
repeating finished work; nothing written here holds an API key, since every text passes the key redactor. The
read-only helpers (``is_planned``, ``read_scene``, ``read_frame``, ``planned_rollouts``,
``recorded_world_success``) serve analyses of finished runs, such as the sim-versus-world benchmark.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from simpact.core.frames import TableFrame
from simpact.core.io import atomic_write, read_json
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import Waypoint
from simpact.errors import SimpactError
from simpact.sim.context import SCREENSHOT_NAME, write_rollout_dir
from simpact.sim.protocol import RecordOptions, Rollout
from simpact.vlm.policy import redact
from simpact.vlm.protocol import VLMReply, VLMRequest
from simpact.vlm.schemas import schema_json


def _json(obj: Any) -> str:
    return redact(json.dumps(obj, indent=1, default=_default))


def _default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    return str(o)


def _image_hash(img) -> str:
    a = np.ascontiguousarray(img)
    return hashlib.sha1(a.tobytes()).hexdigest() + str(a.shape)


class ImageHashes:
    """sha1 of an image's bytes and shape, memoized by object identity (the object is kept alive, so its id is
    not reused) and safe to call from concurrent threads: a request's images are hashed once per run."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._memo: dict[int, tuple[Any, str]] = {}

    def __call__(self, img: Any) -> str:
        with self._lock:
            hit = self._memo.get(id(img))
        if hit is not None and hit[0] is img:
            return hit[1]
        h = _image_hash(img)
        with self._lock:
            self._memo[id(img)] = (img, h)
        return h


def _json_or_none(text: str) -> Any:
    """The JSON value in a reply (for the record and the report); None when there is none."""
    from simpact.actions.parse import extract_json
    from simpact.errors import ActionParseError

    try:
        return extract_json(text)
    except (ActionParseError, RecursionError, ValueError):
        return None


def call_key(request: VLMRequest, backend: str, model: str, image_hash=_image_hash) -> str:
    """sha256 of backend, model, system, text, schema and the images' hashes (``image_hash(img)``), then '#' and
    the request's ``repeat``: the key of a call in a run directory and of the in-run deduplication."""
    hsh = hashlib.sha256()
    for part in (
        backend,
        model,
        request.system,
        request.text,
        schema_json(request.schema),
        *(image_hash(im) for im in request.images),
    ):
        b = part.encode("utf-8")
        hsh.update(len(b).to_bytes(8, "little"))
        hsh.update(b)
    return f"{hsh.hexdigest()}#{request.repeat}"


def rollout_key(scene: SceneSpec, waypoints: Sequence[Waypoint], record: RecordOptions) -> str:
    """sha256 of the scene JSON, the waypoints and the record options: equal keys give equal rollouts. Files the
    scene names enter by the name the run directory gives them (``bring_scene_files``), so a scene and its copy
    saved in a run directory have the same key."""
    h = hashlib.sha256()
    h.update(_portable(scene).model_dump_json().encode())
    h.update(json.dumps([w.model_dump(mode="json") for w in waypoints]).encode())
    h.update(json.dumps(asdict(record), default=str).encode())
    return h.hexdigest()


class RunDir:
    """One run's directory. Safe to use from several threads (calls are numbered under a lock)."""

    def __init__(self, root: str | Path, planner: str = ""):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        meta_path = self.root / "run.json"
        if meta_path.exists():
            self.meta = json.loads(meta_path.read_text())
            self.resumed = True
        else:
            self.meta = {"created": time.strftime("%Y%m%d_%H%M%S"), "planner": planner, "status": "running"}
            atomic_write(meta_path, json.dumps(self.meta, indent=1))
            self.resumed = False
        self._calls: dict[str, Path] = {}
        self._images: dict[str, Path] = {}
        self.image_hash = ImageHashes()
        self._next_call = 0
        for d in sorted((self.root / "calls").glob("[0-9]*_*")) if (self.root / "calls").is_dir() else []:
            self._next_call = max(self._next_call, int(d.name.split("_", 1)[0]) + 1)
            if (d / "reply.json").is_file():
                try:
                    self._calls[json.loads((d / "reply.json").read_text())["key"]] = d
                except (ValueError, KeyError):
                    pass
        self._rollouts: dict[str, Path] = {}
        self._next_rollout = 0
        for d in sorted((self.root / "rollouts").glob("[0-9]*")) if (self.root / "rollouts").is_dir() else []:
            self._next_rollout = max(self._next_rollout, int(d.name) + 1)
            if (d / "rollout.pkl").is_file() and (d / "key.txt").is_file():
                self._rollouts[(d / "key.txt").read_text().strip()] = d

    @property
    def timestamp(self) -> str:
        """The run's creation time: every rollout context of the run carries it, so resumed prompts match."""
        return str(self.meta["created"])

    def set_status(self, status: str, **fields: Any) -> None:
        """Write ``run.json`` with ``status`` and any other top-level ``fields`` (e.g. ``vlm``, ``stopped``)."""
        with self._lock:
            self.meta.update(fields, status=status)
            atomic_write(self.root / "run.json", _json(self.meta))

    # --- inputs ------------------------------------------------------------------------------------------
    def save_observation(self, observation: Observation, name: str = "observation") -> Path:
        d = self.root / name
        if not (d / "robot.json").exists():
            observation.save(d)
        return d

    def load_scene(self, name: str = "scene") -> SceneSpec | None:
        """The run's scene ``name``, or None when it is missing or names a file the run directory lacks (a run
        written before scenes were self-contained: the caller perceives again, and ``save_scene`` repairs it)."""
        p = self.root / name / "scene.json"
        if not p.is_file():
            return None
        scene = SceneSpec.load(p)
        return None if missing_scene_files(scene) else scene

    def save_scene(self, scene: SceneSpec, name: str = "scene", extra: dict | None = None) -> Path:
        """``name/scene.json`` with every file the scene names copied beside it (``name/meshes/``) and named by
        a relative path: the run directory resumes, re-simulates and moves to another machine on its own."""
        d = self.root / name
        local = bring_scene_files(scene, d)
        atomic_write(d / "scene.json", local.model_dump_json(indent=1))
        if extra:
            atomic_write(d / "perception.json", _json(extra))
        return d / "scene.json"

    # --- VLM calls ---------------------------------------------------------------------------------------
    def call_key(self, request: VLMRequest, backend: str, model: str) -> str:
        """sha256 of backend, model, system, text, schema and the images' hashes, then '#' and ``repeat``."""
        return call_key(request, backend, model, self.image_hash)

    def next_call_number(self) -> int:
        """Reserve the next ``calls/NNNN`` number (concurrent calls are numbered in the order they were asked)."""
        with self._lock:
            n = self._next_call
            self._next_call += 1
        return n

    def finished_call(self, key: str) -> tuple[Path, dict] | None:
        d = self._calls.get(key)
        if d is None:
            return None
        return d, json.loads((d / "reply.json").read_text())

    def start_call(self, request: VLMRequest, key: str, backend: str, model: str, number: int | None = None) -> Path:
        n = self.next_call_number() if number is None else number
        d = self.root / "calls" / f"{n:04d}_{request.role}"
        d.mkdir(parents=True, exist_ok=True)
        names = list(request.image_names) + [
            f"fig_{i}.png" for i in range(len(request.image_names), len(request.images))
        ]
        for name, img in zip(names, request.images, strict=True):
            self._save_image(img, d / name)
        atomic_write(
            d / "request.json",
            _json(
                {
                    "key": key,
                    "role": request.role,
                    "backend": backend,
                    "model": model,
                    "system": request.system,
                    "text": request.text,
                    "images": names,
                    "schema": request.schema.__name__ if request.schema is not None else None,
                    "context_keys": sorted(request.context),  # the context itself is embedded in the text as JSON
                }
            ),
        )
        return d

    def _save_image(self, img, path: Path) -> None:
        """PNG of ``img``; an image already written in this run is hard-linked (optimizer prompts resend them)."""
        a = np.ascontiguousarray(img)
        h = self.image_hash(img)
        with self._lock:
            prev = self._images.get(h)
        if prev is not None and prev.exists():
            try:
                os.link(prev, path)
                return
            except OSError:
                pass
        Image.fromarray(a).save(path, compress_level=1)
        with self._lock:
            self._images[h] = path

    def finish_call(self, d: Path, key: str, reply: VLMReply, usage: Any = None) -> None:
        """``reply.json``; with ``usage`` (``simpact.vlm.prices.Usage``) its tokens, whether they are estimated,
        and the cost."""
        parsed = reply.parsed.model_dump(mode="json") if reply.parsed is not None else _json_or_none(reply.text)
        tokens = (
            {
                "input_tokens": usage.input_tokens,
                "output_tokens": usage.output_tokens,
                "tokens_estimated": usage.estimated,
                "cost_usd": usage.cost_usd,
            }
            if usage is not None
            else {"input_tokens": reply.input_tokens, "output_tokens": reply.output_tokens}
        )
        atomic_write(
            d / "reply.json",
            _json(
                {
                    "key": key,
                    "text": reply.text,
                    "parsed": parsed,
                    "model": reply.model,
                    **tokens,
                    "latency_s": round(reply.latency_s, 4),
                }
            ),
        )
        with self._lock:
            self._calls[key] = d

    def fail_call(self, d: Path, error: BaseException) -> None:
        atomic_write(d / "error.json", _json({"error": type(error).__name__, "message": str(error)[:4000]}))

    # --- rollouts ----------------------------------------------------------------------------------------
    def finished_rollout(self, key: str) -> Rollout | None:
        d = self._rollouts.get(key)
        if d is None:
            return None
        return load_rollout(d)

    def reserve_rollout_dir(self) -> Path:
        """A fresh rollouts/NNNN path for a worker to write (write_rollout_dir, rollout.pkl, then key.txt)."""
        with self._lock:
            d = self.root / "rollouts" / f"{self._next_rollout:04d}"
            self._next_rollout += 1
        return d

    def register_rollout(self, key: str, d: Path, rollout: Rollout | None = None) -> None:
        """Record a finished rollout dir; its screenshots become hard-link sources for the call images."""
        shots = {}
        for i, s in enumerate(rollout.snapshots if rollout is not None else ()):
            p = d / SCREENSHOT_NAME.format(i=i)
            if s.screenshot is not None and p.is_file():
                shots[self.image_hash(s.screenshot)] = p
        with self._lock:
            self._rollouts[key] = d
            for h, p in shots.items():
                self._images.setdefault(h, p)

    def rollout_dir(self, key: str) -> Path | None:
        return self._rollouts.get(key)

    # --- results -----------------------------------------------------------------------------------------
    def read_json(self, name: str) -> Any:
        """The JSON file ``name`` of the run, or None when it is missing or unreadable."""
        return read_json(self.root / name)

    def write_json(self, name: str, obj: Any) -> Path:
        p = self.root / name
        atomic_write(p, _json(obj))
        return p


def scene_files(scene: SceneSpec) -> list[tuple[str, str, Path]]:
    """(object name, path as the scene names it, where it resolves) for every file the scene names."""
    return [
        (o.name, rel, scene.resolve(rel))
        for o in scene.objects
        for rel in (o.mesh_file, *o.convex_parts)
        if rel is not None
    ]


def missing_scene_files(scene: SceneSpec) -> list[Path]:
    return [p for _, _, p in scene_files(scene) if not p.is_file()]


def _local_name(obj: str, rel: str) -> str:
    """A relative path that stays below the scene's folder: relative paths without '..' are kept, any other
    (absolute, or leaving the folder) becomes meshes/<object>__<file name>."""
    p = Path(rel)
    if not p.is_absolute() and ".." not in p.parts:
        return p.as_posix()
    return f"meshes/{obj}__{p.name}"


def _portable(scene: SceneSpec) -> SceneSpec:
    """``scene`` naming its files as a run directory does (unchanged, the same object, when it already does)."""
    if all(_local_name(o, rel) == rel for o, rel, _ in scene_files(scene)):
        return scene
    objects = tuple(
        o.model_copy(
            update={
                "mesh_file": _local_name(o.name, o.mesh_file) if o.mesh_file is not None else None,
                "convex_parts": tuple(_local_name(o.name, r) for r in o.convex_parts),
            }
        )
        for o in scene.objects
    )
    return scene.model_copy(update={"objects": objects})


def bring_scene_files(scene: SceneSpec, directory: str | Path) -> SceneSpec:
    """Copy every file ``scene`` names into ``directory`` (under the same relative path, or meshes/ for paths that
    leave it) and return the scene naming them relatively, with ``base_dir`` set to ``directory``."""
    d = Path(directory)
    for obj, rel, src in scene_files(scene):
        dst = d / _local_name(obj, rel)
        if dst.is_file() and (not src.is_file() or os.path.samefile(src, dst)):
            continue  # already in place (a scene loaded from this very directory)
        if not src.is_file():
            raise SimpactError(
                f"object '{obj}': the scene names {rel}, which is not at {src}; nothing to copy into the run directory"
            )
        atomic_write(dst, src.read_bytes())
    return _portable(scene).model_copy(update={"base_dir": str(d.resolve())})


def save_rollout_dir(
    d: Path, key: str, rollout: Rollout, object_names: Sequence[str], timestamp: str, animation: str | None
) -> None:
    """Write one rollout directory; ``key.txt`` comes last, so a directory holding it is complete. The pickle
    leaves the screenshots out: the PNGs ``write_rollout_dir`` writes hold the same pixels (a CEM trial's 240
    rollouts took 600 MB with them), and ``load_rollout`` puts them back."""
    write_rollout_dir(rollout, d, object_names, timestamp=timestamp, animation=animation)
    atomic_write(d / "rollout.pkl", pickle.dumps(_without_screenshots(rollout), protocol=pickle.HIGHEST_PROTOCOL))
    atomic_write(d / "key.txt", key)


def _without_screenshots(rollout: Rollout) -> Rollout:
    return replace(
        rollout,
        snapshots=tuple(replace(s, screenshot=None) for s in rollout.snapshots),
        initial=replace(rollout.initial, screenshot=None),
    )


def load_rollout(d: str | os.PathLike) -> Rollout:
    """The rollout saved in directory ``d``, its screenshots read back from the PNGs beside it (lossless: a
    resumed run shows the VLM the very same pixels). A pickle written with its screenshots loads as it is."""
    d = Path(d)
    with open(d / "rollout.pkl", "rb") as f:
        rollout: Rollout = pickle.load(f)

    def shot(snapshot, name: str):
        if snapshot.screenshot is not None or not (d / name).is_file():
            return snapshot
        with Image.open(d / name) as im:
            return replace(snapshot, screenshot=np.asarray(im.convert("RGB")))

    snapshots = tuple(shot(s, SCREENSHOT_NAME.format(i=i)) for i, s in enumerate(rollout.snapshots))
    return replace(rollout, snapshots=snapshots, initial=shot(rollout.initial, "rollout_screenshot_initial.png"))


# --- reading a finished run ---------------------------------------------------------------------------------
def is_planned(run_dir: str | Path) -> bool:
    """Whether the planning run finished (``result.json`` is written last)."""
    return (Path(run_dir) / "result.json").is_file()


def read_frame(run_dir: str | Path) -> TableFrame:
    """The run's planning (table) frame from ``frame.json``; the identity for a run planned in the world frame."""
    p = Path(run_dir) / "frame.json"
    return TableFrame.from_json(json.loads(p.read_text())) if p.is_file() else TableFrame.identity()


def read_scene(run_dir: str | Path) -> SceneSpec:
    """The perceived scene the planner simulated (planning frame), read as it is."""
    return SceneSpec.load(Path(run_dir) / "scene" / "scene.json")


@dataclass(frozen=True)
class PlannedRollout:
    """One distinct plan the planner simulated: a ``rollouts/NNNN`` of the run directory."""

    rollout_dir: str  # relative to the run directory, e.g. "rollouts/0003"
    stage: str  # "sample", "optimize", ... (the run's history); "unknown" when the history does not name it
    chosen: bool  # the plan the run chose (and, in a bench, executed)
    rollout: Rollout  # as simulated, in the planning (table) frame
    proposals: int = 1  # how many of the run's proposals were this very plan (the offline sampler repeats some)


def planned_rollouts(run_dir: str | Path) -> tuple[PlannedRollout, ...]:
    """Every distinct plan the run simulated, in order, labelled with its stage from ``result.json``'s history.

    A plan proposed twice is one plan (its rollout key, the hash of scene, waypoints and record options, is the
    same, and so is its rollout), even where parallel workers simulated it into several directories: counting
    each copy would weight the repeated plan. The waypoints come from ``rollout.pkl`` (exact; ``rollout.json``
    rounds them to 0.1 mm), so the chosen plan is executed with the very waypoints the run executed."""
    root = Path(run_dir)
    result = read_json(root / "result.json") or {}
    dirs: dict[str, list[Path]] = {}  # key -> its directories, in order
    key_of: dict[str, str] = {}
    for d in sorted((root / "rollouts").glob("[0-9]*")):
        if not ((d / "rollout.pkl").is_file() and (d / "key.txt").is_file()):
            continue  # unfinished (key.txt is written last)
        key = (d / "key.txt").read_text().strip()
        dirs.setdefault(key, []).append(d)
        key_of[f"rollouts/{d.name}"] = key
    stage: dict[str, str] = {}
    proposals: dict[str, int] = {}
    chosen_key = None
    for h in result.get("history") or ():
        hkey = key_of.get(str(h.get("rollout_dir")))
        if hkey is None:
            continue
        stage.setdefault(hkey, str(h.get("stage") or "unknown"))
        proposals[hkey] = proposals.get(hkey, 0) + 1
        if h.get("index") == result.get("chosen_index"):
            chosen_key = hkey
    out = []
    for key, ds in dirs.items():
        with open(ds[0] / "rollout.pkl", "rb") as f:
            rollout = pickle.load(f)  # without its screenshots: nothing here looks at them
        out.append(
            PlannedRollout(
                f"rollouts/{ds[0].name}", stage.get(key, "unknown"), key == chosen_key, rollout, proposals.get(key, 0)
            )
        )
    return tuple(out)


def recorded_world_success(run_dir: str | Path) -> bool | None:
    """The world's verdict the run recorded after executing its chosen plan (``attempt.json``), if any."""
    a = read_json(Path(run_dir) / "attempt.json") or {}
    v = (a.get("world_verdict") or {}).get("success")
    return None if v is None else bool(v)

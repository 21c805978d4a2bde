"""Recipes: one YAML file that rebuilds a set of packaged checkpoints from seeds (``hwm train recipe``).

A recipe is an ordered list of named stages; each stage is one step of the build (demonstrations, CoT traces,
cached φ features, training a component, a DAgger recovery round, packaging) and names the stages whose output
it reads. Every seed and every budget (optimizer steps, episodes, problems) is in the file. The whole file is
validated before anything runs; each error is one line naming the file, the stage and the field.

Each stage writes to ``OUT/<stage>-<key>/``, where the key hashes the stage's resolved config and its inputs'
keys, so a changed stage (or a changed input) gets a new folder and an unchanged one is found again. The folder
holds ``stage.json`` (the resolved config) and, written last, ``done.json``; a finished stage is skipped, an
interrupted one resumes (the trainers resume from their checkpoints, data generation from its staged episodes).
``docs/recipes.md`` describes the format.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import hashlib
import json
import logging
import re
import shutil
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from hwm import seeds
from hwm.configs import ConfigError, coerce, type_name
from hwm.errors import HwmError
from hwm.fileio import atomic_write_json
from hwm.parallel import Interrupted

log = logging.getLogger(__name__)

STAGE_FILE, DONE_FILE = "stage.json", "done.json"
COMPONENTS = ("lwm", "encoder", "vwm", "vwm-pixel", "state", "vla")
SPLITS = ("train", "valid", "eval")
NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")


class RecipeError(HwmError):
    """A recipe that cannot run: a schema error, a bad reference, or inputs that are missing."""


# ---------------------------------------------------------------------------------------------- the schema
# One dataclass per stage kind: its fields are the keys a stage of that kind may have (besides name and kind);
# a field without a default is required.


@dataclass
class DemonstrationsStage:
    """``hwm data generate``: scripted-expert demonstrations (hwm/data/generate.py ``GenerateJob``)."""

    tasks: str | list[str]
    episodes: int
    split: str
    seed_offset: int
    image_size: int = 128
    imperfect: float = 0.1
    aim_error: float = 0.0
    aim_offset: list[float] = field(default_factory=lambda: [0.015, 0.045])
    aim_height: list[float] = field(default_factory=lambda: [0.0, 0.0])
    plan_order: str = "reference"
    place_spot: str = "best"
    backend: str = "builtin"  # the simulator: builtin, or libero (LIBERO's scenes; needs the extra)
    max_steps: int | None = None  # end each episode after this many control steps (None: the env's limit)


@dataclass
class TracesStage:
    """``hwm data traces``: chain-of-thought traces for the logical world model (hwm/data/trace_gen.py)."""

    problems: int
    split: str
    min_steps: int = 1
    max_steps: int = 20
    negatives: int = 3
    short_tasks: bool = True
    state_dropout: float = 0.0
    detours: float = 0.0
    tasks: list[str] = field(default_factory=list)  # also the reference plans of these tasks (a suite or names)


@dataclass
class FeaturesStage:
    """``hwm data cache-features``: φ features of a dataset stage, computed with an encoder stage."""

    data: str
    encoder: str
    batch_size: int = 256


@dataclass
class TrainStage:
    """``hwm train COMPONENT``: one component from a preset, ``set`` overrides and data stages."""

    component: str
    steps: int
    seed: int
    data: list[str]
    preset: str = "tiny"
    set: dict[str, Any] = field(default_factory=dict)
    val_data: str | None = None
    variant: str | None = None
    encoder: str | None = None
    init_from: list[dict[str, Any]] | None = None
    checkpoint_every: int | None = None
    max_episodes: int | None = None


@dataclass
class RecoveryStage:
    """``hwm data recover``: a DAgger round, the expert's takeovers from a policy stage's own states."""

    policy: str
    episodes: int
    seed_offset: int
    policy_steps: int = 160
    policy_prefix: bool = False
    cases: list[str] | None = None
    encoder: str | None = None


@dataclass
class PackageStage:
    """fp16 packaging with a sha256 manifest: component name -> a train stage, or {stage, set}."""

    components: dict[str, Any]
    float16: bool = True
    limit_mb: float = 50.0
    # where the folder is to live (e.g. checkpoints/tiny): the paths its configs hold to their sibling
    # components name it; default the stage's own folder
    path: str | None = None


KINDS: dict[str, type] = {"demonstrations": DemonstrationsStage, "traces": TracesStage, "features": FeaturesStage,
                          "train": TrainStage, "recovery": RecoveryStage, "package": PackageStage}
DATASET_KINDS = ("demonstrations", "recovery", "features")
# Fields a train stage sets itself: they may not also come through ``set``.
OWN_FIELDS = ("steps", "seed", "variant", "init_from")
CHECKPOINT_EVERY = {"lwm": 250, "encoder": 200, "vwm": 250, "vwm-pixel": 250, "state": 250, "vla": 500}
PACKAGED_DEFAULT = {"state": "state-estimator"}  # the runtime's folder name of a component, where it differs


@dataclass
class Stage:
    name: str
    kind: str
    spec: Any  # the kind's dataclass
    index: int  # position in the file

    def refs(self) -> dict[str, str]:
        """{role: stage name} of every stage this one reads, e.g. {"data[0]": "short", "encoder": "enc"}."""
        s, out = self.spec, {}
        if self.kind == "features":
            out = {"data": s.data, "encoder": s.encoder}
        elif self.kind == "train":
            out = {f"data[{i}]": d for i, d in enumerate(s.data)}
            for role in ("val_data", "encoder"):
                if getattr(s, role):
                    out[role] = getattr(s, role)
            for i, rule in enumerate(s.init_from or []):
                out[f"init_from[{i}]"] = rule["stage"]
        elif self.kind == "recovery":
            out = {"policy": s.policy, **({"encoder": s.encoder} if s.encoder else {})}
        elif self.kind == "package":
            out = {f"components.{k}": v["stage"] for k, v in s.components.items()}
        return out


@dataclass
class Recipe:
    path: Path
    name: str
    description: str
    stages: dict[str, Stage]  # in run order (inputs first, otherwise the file's order)

    def packaged_names(self) -> dict[str, str]:
        """{train stage: its component name in a package} over the recipe's package stages."""
        return {v["stage"]: k for st in self.stages.values() if st.kind == "package"
                for k, v in st.spec.components.items()}


def _err(path: Path, stage: str | None, fieldname: str | None, message: str) -> RecipeError:
    where = f"stage {stage!r}" if stage else "top level"
    return RecipeError(f"{path}: {where}" + (f", field {fieldname!r}" if fieldname else "") + f": {message}")


def _check_fields(path: Path, name: str, cls: type, raw: dict[str, Any]) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in raw:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=2)
            hint = f"; did you mean {', '.join(close)}?" if close else f"; known: {', '.join(names)}"
            raise _err(path, name, key, f"unknown field for a {_kind_of(cls)} stage{hint}")
    values = {}
    for f in dataclasses.fields(cls):
        if f.name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise _err(path, name, f.name, f"missing (a {_kind_of(cls)} stage needs {type_name(hints[f.name])})")
            continue
        value = raw[f.name]
        if isinstance(value, str) and not _takes_str(hints[f.name]):  # YAML already typed it: "5" is no int
            raise _err(path, name, f.name, f"takes {type_name(hints[f.name])}, got {value!r}")
        try:
            values[f.name] = coerce(cls, f.name, value)
        except ConfigError:
            raise _err(path, name, f.name, f"takes {type_name(hints[f.name])}, got {value!r}") from None
    return cls(**values)


def _takes_str(tp: Any) -> bool:
    return tp is str or tp is Any or str in typing.get_args(tp)


def _kind_of(cls: type) -> str:
    return next(k for k, c in KINDS.items() if c is cls)


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe file (schema, references, cycles, each train stage's config); nothing runs."""
    path = Path(path)
    if not path.is_file():
        raise RecipeError(f"{path}: no such recipe file")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise RecipeError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
    if not isinstance(doc, dict):
        raise _err(path, None, None, "expected a mapping with 'name' and 'stages'")
    unknown = sorted(set(doc) - {"name", "description", "stages"})
    if unknown:
        raise _err(path, None, unknown[0], "unknown field (known: name, description, stages)")
    if not isinstance(doc.get("name"), str) or not doc["name"]:
        raise _err(path, None, "name", "missing or not a string")
    raw_stages = doc.get("stages")
    if not isinstance(raw_stages, list) or not raw_stages:
        raise _err(path, None, "stages", "missing or not a non-empty list of stages")
    stages: dict[str, Stage] = {}
    for i, raw in enumerate(raw_stages):
        if not isinstance(raw, dict):
            raise _err(path, f"#{i + 1}", None, "a stage is a mapping with name, kind and its fields")
        name = raw.get("name")
        if not isinstance(name, str) or not NAME.match(name):
            raise _err(path, f"#{i + 1}", "name", f"missing or not a lower-case name ([a-z0-9_.-]), got {name!r}")
        if name in stages:
            raise _err(path, name, "name", "defined twice")
        kind = raw.get("kind")
        if kind not in KINDS:
            raise _err(path, name, "kind", f"unknown stage kind {kind!r}; choose from {', '.join(KINDS)}")
        spec = _check_fields(path, name, KINDS[kind], {k: v for k, v in raw.items() if k not in ("name", "kind")})
        stages[name] = Stage(name, kind, spec, i)
    for st in stages.values():
        _check_stage(path, st, stages)
    order = _order(path, stages)
    recipe = Recipe(path, doc["name"], str(doc.get("description") or ""), {n: stages[n] for n in order})
    for st in recipe.stages.values():
        resolve(recipe, st)  # every train stage's config parts: unknown or ill-typed 'set' fields fail here
    return recipe


def _check_stage(path: Path, st: Stage, stages: dict[str, Stage]) -> None:
    s = st.spec

    def ref(fieldname: str, target: str, kinds: tuple[str, ...], component: tuple[str, ...] = ()) -> Stage:
        if target not in stages:
            close = difflib.get_close_matches(target, list(stages), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise _err(path, st.name, fieldname, f"names stage {target!r}, which the recipe does not define{hint}")
        other = stages[target]
        if other.kind not in kinds:
            raise _err(path, st.name, fieldname,
                       f"names {target!r}, a {other.kind} stage; expected {' or '.join(kinds)}")
        if component and other.spec.component not in component:
            raise _err(path, st.name, fieldname, f"names {target!r}, which trains {other.spec.component}; expected "
                       f"{' or '.join(component)}")
        return other

    if st.kind in ("demonstrations", "traces") and s.split not in SPLITS:
        raise _err(path, st.name, "split", f"one of {', '.join(SPLITS)}, got {s.split!r}")
    if st.kind == "demonstrations":
        if s.episodes < 1:
            raise _err(path, st.name, "episodes", "must be >= 1")
        if s.seed_offset < 0 or s.seed_offset + s.episodes > len(seeds.RANGES[s.split]):
            raise _err(path, st.name, "seed_offset", f"the seeds must stay inside the {s.split} range")
        for f in ("aim_offset", "aim_height"):
            if len(getattr(s, f)) != 2:
                raise _err(path, st.name, f, "takes [MIN, MAX]")
    elif st.kind == "traces" and s.problems < 0:
        raise _err(path, st.name, "problems", "must be >= 0")
    elif st.kind == "features":
        ref("data", s.data, ("demonstrations", "recovery"))
        ref("encoder", s.encoder, ("train",), ("encoder",))
    elif st.kind == "train":
        c = s.component
        if c not in COMPONENTS:
            raise _err(path, st.name, "component", f"unknown component {c!r}; choose from {', '.join(COMPONENTS)}")
        if s.steps < 0:
            raise _err(path, st.name, "steps", "must be >= 0")
        wanted = {"lwm": ("traces",), "vwm": ("features",), "state": ("features",)}.get(c, DATASET_KINDS)
        if not s.data and not (c == "encoder" and s.steps == 0):
            raise _err(path, st.name, "data", "names no stage")
        for i, d in enumerate(s.data):
            ref(f"data[{i}]", d, wanted)
        if c == "vwm-pixel" and len(s.data) != 1:
            raise _err(path, st.name, "data", "vwm-pixel trains on one dataset stage")
        if c == "lwm" and len(s.data) != 1:
            raise _err(path, st.name, "data", "lwm trains on one traces stage")
        if s.val_data:
            if c in ("encoder", "vwm-pixel"):
                raise _err(path, st.name, "val_data", f"{c} takes no validation data")
            ref("val_data", s.val_data, wanted)
        for f in OWN_FIELDS:
            if f in s.set:
                raise _err(path, st.name, "set", f"{f!r} is a field of the stage itself ({f}: ...), not of 'set'")
        if c == "vla":
            if s.variant not in ("unguided", "language", "logic", "hwm"):
                raise _err(path, st.name, "variant", f"a vla stage needs unguided, language, logic or hwm, got "
                           f"{s.variant!r}")
            if s.variant == "hwm" and not s.encoder:
                raise _err(path, st.name, "encoder", "the hwm variant needs an encoder stage (its goal tokens)")
        else:
            for f in ("variant", "encoder"):
                if getattr(s, f) is not None:
                    raise _err(path, st.name, f, f"only vla stages take {f!r}")
            if s.init_from is not None and s.component != "vwm":
                raise _err(path, st.name, "init_from", "only vla and vwm stages take 'init_from'")
            if s.init_from and (len(s.init_from) != 1 or s.init_from[0].get("only")):
                raise _err(path, st.name, "init_from", "a vwm stage starts from one earlier vwm stage, whole "
                           "(one rule, no 'only')")
        if s.encoder:
            ref("encoder", s.encoder, ("train",), ("encoder",))
        for i, rule in enumerate(s.init_from or []):
            where = f"init_from[{i}]"
            extra = sorted(set(rule) - {"stage", "only"})
            if extra or not isinstance(rule.get("stage"), str):
                raise _err(path, st.name, where, f"expected {{stage: NAME, only: [prefixes]}}, got {rule!r}")
            only = rule.get("only")
            if only is not None and (not isinstance(only, list) or not only
                                     or not all(isinstance(x, str) and x for x in only)):
                raise _err(path, st.name, f"{where}.only", f"a non-empty list of tensor-name prefixes, got {only!r}")
            ref(where, rule["stage"], ("train",), (s.component,) if s.component == "vwm" else ("vla",))
        if s.init_from is not None and not s.init_from:
            raise _err(path, st.name, "init_from", "an empty list (leave it out to start from scratch)")
    elif st.kind == "recovery":
        policy = ref("policy", s.policy, ("train",), ("vla",))
        if policy.spec.variant not in ("logic", "hwm"):
            raise _err(path, st.name, "policy", f"names {s.policy!r}, a {policy.spec.variant} policy; recovery runs "
                       "a logic or hwm policy")
        if s.encoder:
            ref("encoder", s.encoder, ("train",), ("encoder",))
        if s.seed_offset < 0 or s.seed_offset + s.episodes > len(seeds.TRAIN):
            raise _err(path, st.name, "seed_offset", "the seeds must stay inside the train range")
        if s.cases:
            from hwm.data.recovery import parse_cases

            try:
                parse_cases(s.cases)
            except (HwmError, ValueError) as e:
                raise _err(path, st.name, "cases", str(e)) from None
    elif st.kind == "package":
        if not s.components:
            raise _err(path, st.name, "components", "names no component")
        for k, v in list(s.components.items()):
            v = {"stage": v} if isinstance(v, str) else v
            if not isinstance(v, dict) or set(v) - {"stage", "set"} or not isinstance(v.get("stage"), str):
                raise _err(path, st.name, f"components.{k}", f"a train stage name or {{stage, set}}, got {v!r}")
            if not isinstance(v.get("set", {}), dict):
                raise _err(path, st.name, f"components.{k}.set", "takes a mapping of config fields")
            ref(f"components.{k}", v["stage"], ("train",))
            s.components[k] = {"stage": v["stage"], "set": dict(v.get("set") or {})}


def _order(path: Path, stages: dict[str, Stage]) -> list[str]:
    """The stages with every input before its reader, otherwise in the file's order; a cycle is an error."""
    order: list[str] = []
    state: dict[str, int] = {}  # 1: on the current path, 2: placed

    def visit(name: str, trail: list[str]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            loop = [*trail[trail.index(name):], name]
            raise _err(path, name, None, f"the stages form a cycle: {' -> '.join(loop)}")
        state[name] = 1
        for target in stages[name].refs().values():
            visit(target, [*trail, name])
        state[name] = 2
        order.append(name)

    for name in stages:
        visit(name, [])
    return order


# ----------------------------------------------------------------------------------------- resolved configs


def _tasks(spec: DemonstrationsStage) -> list[str]:
    from hwm.tasks import expand_tasks

    names = spec.tasks if isinstance(spec.tasks, list) else [spec.tasks]
    if spec.backend != "builtin":
        from hwm.sim.backends import get_backend

        return get_backend(spec.backend).task_names(",".join(names))
    return expand_tasks(",".join(names))


def train_parts(st: Stage) -> dict[str, Any]:
    """The config parts (model, training, inference) of a train stage: its preset with ``set``, steps and seed."""
    from hwm.models.registry import config_module

    s = st.spec
    overrides = {**s.set, "steps": s.steps, "seed": s.seed}
    if s.component == "vla":
        overrides["variant"] = s.variant
    return config_module(s.component).config_parts(s.preset, **overrides)


def resolve(recipe: Recipe, st: Stage) -> dict[str, Any]:
    """The stage's resolved config: every setting that decides its output (inputs by stage name)."""
    s, path = st.spec, recipe.path
    try:
        if st.kind == "demonstrations":
            from hwm.sim.backends import BACKENDS

            if s.backend not in BACKENDS:
                raise _err(path, st.name, "backend", f"one of {', '.join(BACKENDS)}, got {s.backend!r}")
            tasks = _tasks(s)
            seed_start = seeds.RANGES[s.split].start + s.seed_offset
            cfg = {"tasks": tasks, "episodes": s.episodes, "split": s.split, "seed_start": seed_start,
                   "image_size": s.image_size, "imperfect": s.imperfect, "aim_error": s.aim_error,
                   "aim_offset": list(s.aim_offset), "aim_height": list(s.aim_height), "plan_order": s.plan_order,
                   "place_spot": s.place_spot}
            # (absent at their defaults, so the stages written before these fields keep their keys)
            if s.backend != "builtin":
                cfg["backend"] = s.backend
            if s.max_steps is not None:
                if s.max_steps < 1:
                    raise _err(path, st.name, "max_steps", f"must be >= 1, got {s.max_steps}")
                cfg["max_steps"] = s.max_steps
            from hwm.data.generate import PLAN_ORDERS
            from hwm.sim.expert import PLACE_SPOTS

            if s.plan_order not in PLAN_ORDERS:
                raise _err(path, st.name, "plan_order", f"one of {', '.join(PLAN_ORDERS)}, got {s.plan_order!r}")
            if s.place_spot not in PLACE_SPOTS:
                raise _err(path, st.name, "place_spot", f"one of {', '.join(PLACE_SPOTS)}, got {s.place_spot!r}")
            return cfg
        if st.kind == "traces":
            cfg = {**dataclasses.asdict(s), "seed_start": seeds.RANGES[s.split].start,
                   "short_tasks": s.short_tasks and s.split == "train"}
            if s.tasks:  # (absent when empty, so older stages keep their keys)
                from hwm.sim.backends import task_names

                cfg["tasks"] = task_names(",".join(s.tasks))
            else:
                del cfg["tasks"]
            return cfg
        if st.kind == "features":
            return {"data": s.data, "encoder": s.encoder, "batch_size": s.batch_size}
        if st.kind == "train":
            try:
                parts = train_parts(st)
            except HwmError as e:
                raise _err(path, st.name, "set", str(e)) from None
            cfg = {part: dataclasses.asdict(c) for part, c in parts.items()}
            if st.spec.component in ("vla", "vwm"):
                cfg["training"]["init_from"] = None  # the stage's init_from rules (paths are known at run time)
            return {"component": s.component, "preset": s.preset, "variant": s.variant, "data": list(s.data),
                    "val_data": s.val_data, "encoder": s.encoder, "init_from": s.init_from,
                    "checkpoint_every": s.checkpoint_every or CHECKPOINT_EVERY[s.component],
                    "max_episodes": s.max_episodes, **cfg}
        if st.kind == "recovery":
            return {**dataclasses.asdict(s), "seed_start": seeds.TRAIN.start + s.seed_offset}
        return {"components": s.components, "float16": s.float16, "limit_mb": s.limit_mb,
                **({"path": s.path} if s.path else {})}
    except RecipeError:
        raise
    except HwmError as e:
        raise _err(path, st.name, None, str(e)) from None


# --------------------------------------------------------------------------------------------- the plan


@dataclass
class Planned:
    """A stage as this run sees it: its key, folder and where its output comes from."""

    stage: Stage
    config: dict[str, Any]
    key: str
    folder: Path
    source: str  # "run" | "done" | "from" (taken from a packaged folder) | "skip" (not needed)
    product: Path  # the dataset / traces / model / package folder that readers use
    seconds: float | None = None  # estimated
    left_out: list[str] = field(default_factory=list)  # a partial package's components that have no stage output

    @property
    def done(self) -> bool:
        return (self.folder / DONE_FILE).is_file()


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:10]


def _product(st: Stage, folder: Path) -> Path:
    if st.kind in DATASET_KINDS:
        return folder / "data"
    if st.kind == "traces":
        return folder / "traces"
    if st.kind == "train":
        return folder / "run" / "model"
    return folder  # package: the packaged folder itself


def plan(recipe: Recipe, out: str | Path, only: list[str] | None = None, from_dir: str | Path | None = None,
         partial: bool = False) -> list[Planned]:
    """Key every stage, decide which run, and check that every stage that runs finds its inputs.

    ``partial``: a package stage leaves out the components whose stages are neither done, run nor packaged in
    ``from_dir`` (a rebuild in progress, packaged so that a later run reads what is done) instead of refusing."""
    out = Path(out)
    if only:
        unknown = [n for n in only if n not in recipe.stages]
        if unknown:
            close = difflib.get_close_matches(unknown[0], list(recipe.stages), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise RecipeError(f"{recipe.path}: --only names stage {unknown[0]!r}, which the recipe does not "
                              f"define{hint}")
    if from_dir is not None and not only:
        raise RecipeError("--from takes earlier stages from a packaged folder for the stages given with --only")
    packaged: dict[str, Any] = {}
    if from_dir is not None:
        from hwm.training.package import MANIFEST

        manifest = Path(from_dir) / MANIFEST
        if not manifest.is_file():
            raise RecipeError(f"--from {from_dir}: {MANIFEST} is missing (not a packaged checkpoints folder)")
        from hwm.models.integrity import read_manifest

        packaged = read_manifest(manifest)["components"]
    names = recipe.packaged_names()
    plans: dict[str, Planned] = {}
    for name, st in recipe.stages.items():
        cfg = resolve(recipe, st)
        refs = st.refs()
        pkg = names.get(name, PACKAGED_DEFAULT.get(getattr(st.spec, "component", ""), name))
        if st.kind == "train" and only and name not in only and pkg in packaged:
            # Taken from the packaged folder: its key is that of its files, so readers are keyed by what they read.
            key = "pkg" + _hash({n: f["sha256"] for n, f in packaged[pkg]["files"].items()})[:7]
            folder = Path(from_dir) / pkg
            plans[name] = Planned(st, cfg, key, folder, "from", folder)
            continue
        left_out = []
        if partial and st.kind == "package":  # what it leaves out is part of its key: a fuller one is another
            left_out = [c for c, v in st.spec.components.items() if plans[v["stage"]].source == "skip"]
            refs = {r: t for r, t in refs.items() if r.split(".", 1)[1] not in left_out}
        inputs = {r: plans[t].key for r, t in refs.items()}
        key = _hash({"kind": st.kind, "config": cfg, "inputs": inputs, **({"left_out": left_out} if left_out else {})})
        folder = out / f"{name}-{key}"
        p = Planned(st, cfg, key, folder, "run", _product(st, folder), left_out=left_out)
        if only and name not in only:
            p.source = "done" if p.done else "skip"
        elif p.done:
            p.source = "done"
        p.seconds = estimate_seconds(st, cfg, data=plans[st.spec.data].config if st.kind == "features" else None)
        plans[name] = p
    # Every stage that runs needs its inputs: done, taken from --from, or run before it in this call.
    for p in plans.values():
        if p.source != "run":
            continue
        if p.left_out and len(p.left_out) == len(p.stage.spec.components):
            raise _err(recipe.path, p.stage.name, "components", "--partial: none of its components is done, "
                       "run or packaged in --from")
        for role, target in p.stage.refs().items():
            q = plans[target]
            if q.source == "skip" and role.split(".", 1)[-1] not in p.left_out:
                fix = f"run it too (--only {p.stage.name} {target}) or give --from"
                others = sorted(out.glob(f"{target}-*/done.json"))
                taken = sorted(_packaged_ancestors(plans, target))
                if others and taken:
                    # Done, but from other inputs: the packaged components stand in for their stages.
                    fix = (f"{others[0].parent} is done from the recipe's own {', '.join(taken)}, which --from "
                           f"replaces with the packaged one: add {' '.join(taken)} to --only, or drop --from")
                raise _err(recipe.path, p.stage.name, role.split("[")[0].split(".")[0],
                           f"input stage {target!r} is neither done in {out} nor packaged in --from"
                           f"{' ' + str(from_dir) if from_dir else ''}: {fix}")
    return list(plans.values())


def _packaged_ancestors(plans: dict[str, Planned], name: str) -> set[str]:
    """The stages upstream of ``name`` whose output this run takes from the packaged folder."""
    found: set[str] = set()
    for target in plans[name].stage.refs().values():
        found |= {target} if plans[target].source == "from" else _packaged_ancestors(plans, target)
    return found


# Rough seconds per unit on a 2-core CPU: train steps at the preset's batch size, episodes per worker, trace
# problems. hwm 0.3 runs of recipes/tiny.yaml, one thread per stage beside a second job (encoder, vwm-pixel, state);
# the others from the earlier tiny runs. An estimate, not a promise.
STEP_SECONDS = {"lwm": 0.72, "encoder": 0.38, "vwm": 0.44, "vwm-pixel": 4.8, "state": 0.77, "vla": 0.33}
REFERENCE_BATCH = {"lwm": 32, "encoder": 48, "vwm": 64, "vwm-pixel": 32, "state": 64, "vla": 32}
PRESET_SPEED = {"micro": 0.05, "tiny": 1.0}  # paper: a GPU job, not estimated here


def estimate_seconds(st: Stage, cfg: dict[str, Any], workers: int = 2, data: dict[str, Any] | None = None
                     ) -> float | None:
    """``data``: a features stage's input stage's resolved config (its episodes set the cost)."""
    s = st.spec
    if st.kind == "demonstrations":
        if cfg.get("backend") == "libero":  # LIBERO's scenes rendered in software: 155-200 s an episode here at
            return 180.0 * s.episodes / workers + 10  # 64-256 px (the kitchen's geometry costs, not its pixels)
        # hwm 0.3: 200 short episodes took 148 s and 200 LoHo ones 433 s in one worker (the other core busy)
        per = 2.3 if any(t.startswith("loho/") for t in cfg["tasks"]) else 0.8
        return per * s.episodes * (s.image_size / 128) ** 2 / workers + 5
    if st.kind == "traces":  # 3000 tiny-recipe problems took 31 min with 2 workers on a busy 2-core machine
        return 0.6 * s.problems / workers + 3
    if st.kind == "features":  # one core: 200 short episodes took 86 s, 200 LoHo episodes about 6 min
        if data is None or "episodes" not in data:  # not a demonstrations stage
            return 30.0
        per = 1.8 if any(t.startswith("loho/") for t in data["tasks"]) else 0.45
        return per * data["episodes"] * (data["image_size"] / 128) ** 2 + 5
    if st.kind == "recovery":
        # hwm 0.3, one worker, the other core busy: the tiny base policy's 600 short-task takeovers took 17 min
        # (1.7 s each), with policy_prefix (the policy runs the handed-over step first) 2.7 s each; rounds on LoHo
        # cases (the plan's earlier steps first) are not measured yet
        loho = any(c.startswith("loho/") for c in s.cases or [])
        per = 12.0 if loho else 2.7 if s.policy_prefix else 1.7
        return per * s.episodes / workers + 10
    if st.kind == "package":
        return 10.0
    speed = PRESET_SPEED.get(s.preset)
    if speed is None:
        return None
    batch = cfg["training"].get("batch_size", REFERENCE_BATCH[s.component])
    return s.steps * STEP_SECONDS[s.component] * speed * batch / REFERENCE_BATCH[s.component] + 10


def format_seconds(seconds: float | None) -> str:
    if seconds is None:
        return "n/a (GPU scale)"
    if seconds < 90:
        return f"~{seconds:.0f} s"
    if seconds < 5400:
        return f"~{seconds / 60:.0f} min"
    return f"~{seconds / 3600:.1f} h"


def describe(p: Planned) -> str:
    s = p.stage.spec
    where = f" in {s.backend}" if getattr(s, "backend", "builtin") != "builtin" else ""
    named = f" + the plans of {', '.join(s.tasks)}" if getattr(s, "tasks", None) else ""
    what = {"demonstrations": lambda: f"{s.episodes} episodes of {s.tasks}{where} ({s.split} seeds +{s.seed_offset})",
            "traces": lambda: f"{s.problems} problems ({s.split} seeds){named}",
            "features": lambda: f"phi of {s.data} with {s.encoder}",
            "train": lambda: f"{s.component}{' ' + s.variant if s.variant else ''} ({s.preset}), {s.steps} steps",
            "recovery": lambda: f"{s.episodes} episodes of {s.policy}",
            "package": lambda: f"{len(s.components) - len(p.left_out)} components"
            + (f" ({len(p.left_out)} left out: {', '.join(p.left_out)})" if p.left_out else "")}[p.stage.kind]()
    return f"{p.stage.kind}: {what}"


# --------------------------------------------------------------------------------------- parameter counts


def parameter_count(recipe: Recipe, st: Stage) -> tuple[int, str]:
    """(parameters, how counted) of a train stage's model, built from its config without loading weights."""
    from hwm.training.params import count_parameters

    parts = train_parts(st)
    s = st.spec
    encoder = recipe.stages[s.encoder] if s.encoder else None
    if s.component in ("vwm", "state"):
        encoder = recipe.stages[recipe.stages[s.data[0]].spec.encoder]
    enc_parts = train_parts(encoder) if encoder else None
    return count_parameters(s.component, parts, enc_parts["model"] if enc_parts else None)


# ---------------------------------------------------------------------------------------------- running


@dataclass
class RunOptions:
    threads: int | None = None  # torch threads of the train stages
    workers: int = 2  # data-generation worker processes
    echo: Callable[[str], None] = print
    # Called with the stage before it runs (tests simulate an interruption from here).
    before_stage: Callable[[Planned], None] | None = None


def run_recipe(recipe: Recipe, out: str | Path, only: list[str] | None = None, from_dir: str | Path | None = None,
               options: RunOptions | None = None, partial: bool = False) -> list[Planned]:
    """Run the recipe's stages in order (see the module doc); returns the plan with each stage's folder."""
    opts = options or RunOptions()
    out = Path(out)
    plans = plan(recipe, out, only, from_dir, partial)
    by_name = {p.stage.name: p for p in plans}
    todo = [p for p in plans if p.source == "run"]
    out.mkdir(parents=True, exist_ok=True)
    for i, p in enumerate(todo, 1):
        opts.echo(f"[{i}/{len(todo)}] {p.stage.name}: {describe(p)} (estimate {format_seconds(p.seconds)}) "
                  f"-> {p.folder}")
        p.folder.mkdir(parents=True, exist_ok=True)
        inputs = {role: {"stage": t, "key": by_name[t].key} for role, t in p.stage.refs().items()}
        record = {"recipe": str(recipe.path), "recipe_name": recipe.name, "stage": p.stage.name, "kind": p.stage.kind,
                  "key": p.key, "inputs": inputs, "config": p.config}
        atomic_write_json(p.folder / STAGE_FILE, record, sort_keys=True)
        if opts.before_stage:
            opts.before_stage(p)
        t0 = time.time()
        try:
            RUNNERS[p.stage.kind](recipe, p, by_name, opts)
        except KeyboardInterrupt as err:
            # A trainer or the parallel map has already said how to resume (hwm.parallel.Interrupted); a stage
            # left without done.json runs again and resumes from its checkpoints or staged episodes.
            how = "" if isinstance(err, Interrupted) else ": run the same command again to resume it"
            opts.echo(f"interrupted in stage {p.stage.name}{how}")
            raise
        seconds = time.time() - t0
        # Atomic: a done.json cut short by a kill must not mark an unfinished stage as done.
        atomic_write_json(p.folder / DONE_FILE, {"finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                                                 "seconds": round(seconds, 1)}, indent=None)
        _link(out, p)
        opts.echo(f"      {p.stage.name} done in {format_seconds(seconds).lstrip('~')}")
        p.source = "done"
    for p in plans:
        if p.source == "done":
            _link(out, p)
    return plans


def install(p: Planned) -> Path:
    """Copy a finished package stage's folder (its components and manifest; not the runner's records) to the
    stage's ``path``, replacing what is there; the installed folder is verified against its manifest."""
    from hwm.models.integrity import MANIFEST
    from hwm.training.package import verify

    if p.stage.kind != "package" or not p.done:
        raise RecipeError(f"--install: stage {p.stage.name!r} is not a finished package stage")
    if not p.config.get("path"):
        raise RecipeError(f"--install: package stage {p.stage.name!r} names no `path` to install to")
    dest = Path(p.config["path"])
    names = list(json.loads((p.folder / MANIFEST).read_text())["components"])
    tmp = dest.with_name(dest.name + ".installing")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in names:
        shutil.copytree(p.folder / name, tmp / name)
    shutil.copy2(p.folder / MANIFEST, tmp / MANIFEST)
    verify(tmp)
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    return dest


def _link(out: Path, p: Planned) -> None:
    """OUT/<stage> -> the stage's newest folder, for people (the runner itself always goes by key)."""
    link = out / p.stage.name
    if link.exists() and not link.is_symlink():
        return
    if link.is_symlink():
        link.unlink()
    link.symlink_to(p.folder.name)


def _set_threads(opts: RunOptions) -> None:
    if opts.threads:
        import torch

        torch.set_num_threads(opts.threads)


def _run_demonstrations(recipe: Recipe, p: Planned, plans: dict[str, Planned], opts: RunOptions) -> None:
    from hwm.data.generate import GenerateJob, generate

    c = p.config
    job = GenerateJob(out=str(p.product), tasks=c["tasks"], episodes=c["episodes"], seed_start=c["seed_start"],
                      image_size=c["image_size"], imperfect=c["imperfect"], aim_error=c["aim_error"],
                      aim_offset=tuple(c["aim_offset"]), aim_height=tuple(c["aim_height"]),
                      plan_order=c["plan_order"], place_spot=c["place_spot"], backend=c.get("backend", "builtin"),
                      max_steps=c.get("max_steps"))
    generate(job, workers=opts.workers)


def _run_traces(recipe: Recipe, p: Planned, plans: dict[str, Planned], opts: RunOptions) -> None:
    from hwm.data.trace_gen import TraceJob, generate_traces

    c = p.config
    job = TraceJob(out=str(p.product), seed_start=c["seed_start"], n_problems=c["problems"],
                   min_steps=c["min_steps"], max_steps=c["max_steps"], negatives_per_step=c["negatives"],
                   include_short_tasks=c["short_tasks"], state_dropout=c["state_dropout"], detours=c["detours"],
                   tasks=tuple(c.get("tasks", ())))
    generate_traces(job, workers=opts.workers)


def _run_features(recipe: Recipe, p: Planned, plans: dict[str, Planned], opts: RunOptions) -> None:
    """A dataset view: the source dataset's files linked, its φ cache (of this encoder) written here, so two
    encoders never share a cache and the source folder stays as it was."""
    from hwm.models.encoder.features import cache_features, default_cache_dir

    _set_threads(opts)
    src = plans[p.stage.spec.data].product.resolve()
    view = p.product
    view.mkdir(parents=True, exist_ok=True)
    for entry in src.iterdir():
        if entry.name in ("features", "staging"):
            continue
        link = view / entry.name
        if not link.exists():
            link.symlink_to(entry)
    cache_features(view, plans[p.stage.spec.encoder].product, default_cache_dir(view),
                   batch_size=p.config["batch_size"])


def _run_recovery(recipe: Recipe, p: Planned, plans: dict[str, Planned], opts: RunOptions) -> None:
    from hwm.data.recovery import AFTER_STEP_CASES, RecoveryJob, generate_recovery, parse_cases

    c, s = p.config, p.stage.spec
    encoder = str(plans[s.encoder].product) if s.encoder else None
    # The loader and the completion rule of `hwm data recover` (the runtime's, passed by name: no import of it).
    job = RecoveryJob(out=str(p.product), policy=str(plans[s.policy].product), episodes=c["episodes"],
                      seed_start=c["seed_start"], policy_steps=c["policy_steps"], policy_prefix=c["policy_prefix"],
                      encoder=encoder, policy_loader="hwm.models.vla.policy_vla:load_for_recovery",
                      completion_steps=COMPLETION_STEPS,
                      # the policy runs as its stage trained it, also when taken from a package that set otherwise
                      inference=plans[s.policy].config.get("inference"))
    if c["cases"]:
        job.cases = [list(x) for x in parse_cases(c["cases"])]
    elif c["policy_prefix"]:
        job.cases = [list(x) for x in AFTER_STEP_CASES]
    generate_recovery(job, workers=opts.workers)


COMPLETION_STEPS = 10  # = hwm.runtime.controller.COMPLETION_STEPS (the runtime layer is above this one)


def _run_train(recipe: Recipe, p: Planned, plans: dict[str, Planned], opts: RunOptions) -> None:
    _set_threads(opts)
    s, c = p.stage.spec, p.config
    parts = train_parts(p.stage)
    run = p.folder / "run"
    data = [str(plans[d].product) for d in s.data]
    val = str(plans[s.val_data].product) if s.val_data else None
    every = c["checkpoint_every"]
    if s.component == "lwm":
        from hwm.training.lwm import train_lwm

        train_lwm(parts["model"], parts["training"], data[0], run, val, checkpoint_every=every,
                  inference=parts["inference"])
    elif s.component == "encoder":
        from hwm.models.encoder.modeling_encoder import VisionEncoder
        from hwm.training.encoder import train_encoder

        if parts["model"].backbone == "pretrained":
            VisionEncoder(parts["model"], parts["training"]).save(run / "model")
        else:
            train_encoder(parts["model"], parts["training"], data, run, checkpoint_every=every,
                          max_episodes=s.max_episodes)
    elif s.component == "vwm":
        from hwm.training.vwm import train_vwm

        training = parts["training"]
        if s.init_from:
            training = dataclasses.replace(training, init_from=str(plans[s.init_from[0]["stage"]].product))
        train_vwm(parts["model"], training, data, run, val_dataset=val, checkpoint_every=every,
                  inference=parts["inference"])
    elif s.component == "vwm-pixel":
        from hwm.training.pixel_vwm import train_pixel

        train_pixel(parts["model"], parts["training"], data[0], run, checkpoint_every=every)
    elif s.component == "state":
        from hwm.training.state import train_state

        if parts["model"].backbone == "vlm":
            raise RecipeError(f"{recipe.path}: stage {s.component!r}: the vlm state estimator is a prompted "
                              "vision-language model (hwm/models/state/vlm_state.py); there is nothing to train")

        train_state(parts["model"], parts["training"], data, run, checkpoint_every=every, val_dataset=val)
    else:
        from hwm.training.vla import train_vla

        training = parts["training"]
        if s.init_from:
            rules = [{"path": str(plans[r["stage"]].product), **({"only": r["only"]} if r.get("only") else {})}
                     for r in s.init_from]
            training = dataclasses.replace(training, init_from=rules)
        encoder = str(plans[s.encoder].product) if s.encoder else None
        train_vla(parts["model"], training, data, run, val, encoder_path=encoder, inference=parts["inference"],
                  checkpoint_every=every, cache_dir=p.folder.parent / ".cache" / "vla", max_episodes=s.max_episodes)


def _run_package(recipe: Recipe, p: Planned, plans: dict[str, Planned], opts: RunOptions) -> None:
    from hwm.training.package import keep_components, package, repackaging_changes

    comps = {k: v for k, v in p.stage.spec.components.items() if k not in p.left_out}
    # Paths of the working directory that the packaged configs may hold (an encoder, a warm start's source):
    # a stage packaged here becomes its packaged folder (under ``path``, where the package is to live), any other
    # one a reference to its stage.
    home = Path(p.config["path"]) if p.config.get("path") else p.folder
    replace: dict[str, str] = {}
    packaged_as = {v["stage"]: k for k, v in comps.items()}
    for q in plans.values():
        if q.stage.kind in ("train", "features"):
            new = str(home / packaged_as[q.stage.name]) if q.stage.name in packaged_as else \
                f"recipe:{recipe.path.name}#{q.stage.name}"
            if q.source == "from" and not p.config.get("path"):
                continue  # a taken component's paths are rewritten only to name where this package is to live
            for form in _path_forms(q.folder):
                replace[form] = new
    spec = {}
    for name, v in comps.items():
        q = plans[v["stage"]]
        stage_record = {"stage": v["stage"], "key": q.key, "config": q.config,
                        "inputs": {role: {"stage": t, "key": plans[t].key} for role, t in q.stage.refs().items()}}
        entry = {"source": str(q.product), "recipe": recipe_label(recipe.path), "stage": v["stage"],
                 "seed": q.config.get("training", {}).get("seed"), "stage_config": stage_record,
                 "source_label": f"recipe {recipe_label(recipe.path)}, stage {v['stage']} (key {q.key})",
                 "replace_paths": replace}
        if q.source == "from":  # what made it is in the manifest of the folder it came from
            entry.update(source_label=f"packaged {q.folder}", seed=None,
                         stage_config={"stage": v["stage"], "key": q.key, "taken_from": str(q.folder)})
        if v["set"]:
            entry["set"] = v["set"]
        spec[name] = entry
    taken = {name for name, v in comps.items() if plans[v["stage"]].source == "from"}
    if not taken:
        package(spec, p.folder, limit_mb=p.config["limit_mb"], float16=p.config["float16"])
        return
    # Components taken from a packaged folder (--from) are kept byte for byte with their manifest entries (what
    # made them stays recorded); only the stages rebuilt here are packaged anew.
    from_dir = next(plans[comps[name]["stage"]].folder.parent for name in sorted(taken))
    if p.folder.exists():
        shutil.rmtree(p.folder)
    shutil.copytree(from_dir, p.folder)
    kept = keep_components(p.folder, list(comps))  # the packaged folder may hold components this stage does not
    rebuilt = sorted(set(comps) - taken)
    # A taken component whose packaged settings are not this stage's `set` (a rebuild folder keeps the trained
    # ones) is packaged again from its packaged copy with the set applied, its record of what made it kept
    # (package() writes the files, config and dtype anew).
    for name in sorted(taken):
        v = comps[name]
        if repackaging_changes(name, p.folder / name / "config.json", v["set"], replace):
            spec[name] = {**kept[name], "source": str(plans[v["stage"]].folder), "source_label": kept[name]["source"],
                          "replace_paths": replace, **({"set": v["set"]} if v["set"] else {})}
            rebuilt.append(name)
    if rebuilt:
        package(spec, p.folder, limit_mb=p.config["limit_mb"], float16=p.config["float16"], only=rebuilt)


def _path_forms(folder: Path) -> set[str]:
    """The ways a config may spell ``folder``: as given, absolute, relative to the working directory."""
    forms = {str(folder), str(folder.resolve())}
    with contextlib.suppress(ValueError):  # outside it
        forms.add(str(folder.resolve().relative_to(Path.cwd().resolve())))
    return forms


def recipe_label(path: Path) -> str:
    """The recipe file as a manifest records it: relative to the working directory when inside it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return path.name


RUNNERS: dict[str, Callable[[Recipe, Planned, dict[str, Planned], RunOptions], None]] = {
    "demonstrations": _run_demonstrations, "traces": _run_traces, "features": _run_features, "train": _run_train,
    "recovery": _run_recovery, "package": _run_package}

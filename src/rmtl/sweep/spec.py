"""Sweep files: presets (with overrides) x seeds, trial resources, the final evaluation.

A sweep file is YAML::

    name: oracle-grid            # the sweep directory's name (default: the file's stem)
    out_dir: runs/sweeps         # where sweep directories go
    seeds: [0, 1]                # every trial entry runs once per seed (run.seed)
    set: {run.total_steps: 150000, run.threads: 1}   # overrides for every trial
    resources: {cpu: 1, gpu: 0}  # per trial (Ray resources; gpu may be a fraction)
    max_concurrent: null         # at most this many trials at once (null: as resources allow)
    eval: {episodes: 200, difficulty: 1.0, seed: 0, n_envs: 8}   # after training (null: none)
    trials:
      - preset: oracle
      - name: no_curriculum      # the group's label (default: the preset, / -> -)
        preset: oracle
        set: {curriculum.enabled: false}
        resources: {cpu: 2}      # this entry's own resources
      - name: manager            # Stage 2 over another sweep's trial of the same seed
        preset: stage2
        worker: runs/sweeps/oracle-grid/trials/oracle-seed{seed}@140k

``set`` is a mapping of dotted keys to values (or a list of ``KEY=VALUE`` strings, as ``--set``).
Each trial is an ordinary rmtl run directory ``SWEEP_DIR/trials/<label>-seed<seed>``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from rmtl.config.load import CONFIG_DIR, load_config
from rmtl.config.schema import _RUN_NAME
from rmtl.errors import ConfigError

SWEEP_DIR = CONFIG_DIR / "sweeps"
SPEC_NAME = "sweep.yaml"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)


class _Named(_Strict):
    """A ``name`` that is one folder name and a ``set`` of overrides (mapping or KEY=VALUE list);
    the subclasses declare both fields with their own meaning."""

    @field_validator("set", mode="before", check_fields=False)
    @classmethod
    def _set(cls, v):
        return _as_overrides(v, "set")

    @field_validator("name", check_fields=False)
    @classmethod
    def _name(cls, v):
        if v is not None and not _RUN_NAME.match(v):
            raise ValueError("one folder name: letters, digits and . _ + = - (no / or ..)")
        return v


def _as_overrides(value: Any, key: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, dict):
        out = []
        for k, v in value.items():
            dumped = yaml.safe_dump(v, default_flow_style=True, width=10**6).strip()
            out.append(f"{k}={dumped.removesuffix('...').strip()}")
        return out
    if isinstance(value, list) and all(isinstance(x, str) for x in value):
        return list(value)
    raise ValueError(f"{key}: a mapping of dotted keys to values, or a list of KEY=VALUE strings")


class Resources(_Strict):
    """Ray resources of one trial."""

    cpu: float = Field(1.0, gt=0)
    """CPUs per trial."""
    gpu: float = Field(0.0, ge=0)
    """GPUs per trial (a fraction shares a GPU between trials)."""


class EvalSpec(_Strict):
    """The paired-seed evaluation at the end of each trial (``rmtl eval``)."""

    episodes: int = Field(200, ge=1)
    difficulty: float = Field(1.0, ge=0.0, le=1.0)
    seed: int = 0
    n_envs: int = Field(8, ge=1)


class TrialSpec(_Named):
    """One entry of ``trials``: a preset with overrides, run once per seed."""

    preset: str
    """Preset name or YAML path (as ``rmtl train``)."""
    name: str | None = None
    """Label of this entry's group in the report (default: the preset, ``/`` -> ``-``)."""
    set: list[str] = Field(default_factory=list)
    """Overrides of this entry (mapping or KEY=VALUE list), after the sweep's ``set``."""
    resources: Resources | None = None
    """This entry's resources (default: the sweep's)."""
    seeds: list[int] | None = None
    """This entry's seeds (default: the sweep's)."""
    worker: str | None = None
    """A Stage-2 entry: the Stage-1 worker (run directory, ``RUN@STEP`` or checkpoint) its
    preset trains a manager over; ``{seed}`` is replaced by the trial's seed."""

    @property
    def label(self) -> str:
        return self.name or self.preset.removesuffix(".yaml").replace("/", "-")


class SweepSpec(_Named):
    """A whole sweep file."""

    name: str | None = None
    """Sweep directory name (default: the sweep file's stem)."""
    out_dir: str = "runs/sweeps"
    """Parent folder of the sweep directory."""
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    """Seeds every entry runs with (``run.seed``)."""
    set: list[str] = Field(default_factory=list)
    """Overrides for every trial (mapping or KEY=VALUE list)."""
    resources: Resources = Field(default_factory=Resources)
    """Resources of each trial."""
    max_concurrent: int | None = Field(None, ge=1)
    """At most this many trials at once (null: as many as the resources allow)."""
    eval: EvalSpec | None = Field(default_factory=EvalSpec)
    """The final evaluation of each trial (null: none)."""
    trials: list[TrialSpec] = Field(min_length=1)
    """The presets of the grid."""


class Trial(BaseModel):
    """One run of the sweep: an entry at one seed."""

    name: str
    group: str
    seed: int
    preset: str
    overrides: list[str]
    resources: Resources
    worker: str | None = None

    def run_dir(self, sweep_dir: Path) -> Path:
        return Path(sweep_dir) / "trials" / self.name


def resolve_sweep_file(name_or_path: str | Path) -> Path:
    """A sweep YAML path, or the name of one shipped in ``rmtl/configs/sweeps/``."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    for cand in (SWEEP_DIR / p, SWEEP_DIR / f"{p}.yaml"):
        if cand.is_file():
            return cand
    shipped = sorted(q.stem for q in SWEEP_DIR.glob("*.yaml"))
    raise ConfigError(f"sweep file '{name_or_path}' not found; shipped: {', '.join(shipped)}")


def parse_sweep(data: Any, source: str = "sweep file") -> SweepSpec:
    """Validate a sweep file's contents; one line naming the key on error."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping")
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err.get("loc", ())) or "<sweep>"
        if err["type"] == "extra_forbidden":
            raise ConfigError(f"{source}: unknown key '{key}'") from None
        msg = err["msg"].removeprefix("Value error, ")
        raise ConfigError(f"{source}: key '{key}': {msg}") from None
    return spec


def load_sweep(path: str | Path) -> tuple[SweepSpec, Path]:
    p = resolve_sweep_file(path)
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None
    spec = parse_sweep(data, str(p))
    if spec.name is None:
        spec.name = p.stem
    return spec, p


def expand(spec: SweepSpec, check: bool = True) -> list[Trial]:
    """The sweep's trials, in file order (entry by entry, seed by seed).

    With ``check`` each trial's config is loaded now, so a bad preset or override stops the
    sweep before anything runs, with one line naming ``trials[i]``.
    """
    trials: list[Trial] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(spec.trials):
        label = entry.label
        if label in seen:
            raise ConfigError(
                f"trials[{i}]: label '{label}' is also trials[{seen[label]}]'s; give one a name"
            )
        seen[label] = i
        for seed in entry.seeds if entry.seeds is not None else spec.seeds:
            overrides = [*spec.set, *entry.set, f"run.seed={seed}"]
            t = Trial(
                name=f"{label}-seed{seed}",
                group=label,
                seed=seed,
                preset=entry.preset,
                overrides=overrides,
                resources=entry.resources or spec.resources,
                worker=None if entry.worker is None else entry.worker.format(seed=seed),
            )
            if check:
                try:
                    cfg = load_config(t.preset, [*t.overrides, f"run.name={t.name}"])
                except ConfigError as exc:
                    raise ConfigError(f"trials[{i}] ({label}): {exc}") from None
                if cfg.selector.kind == "manager" and t.worker is None:
                    raise ConfigError(
                        f"trials[{i}] ({label}): a Stage-2 preset needs a worker (the entry's "
                        "`worker:`, a Stage-1 run directory)"
                    )
                if t.worker is not None and cfg.selector.kind != "manager":
                    raise ConfigError(
                        f"trials[{i}] ({label}): `worker:` is for Stage-2 presets; "
                        f"{t.preset} is a Stage-1 preset"
                    )
            trials.append(t)
    return trials


def sweep_dir_of(spec: SweepSpec) -> Path:
    return Path(spec.out_dir).expanduser() / str(spec.name)


def dump_spec(spec: SweepSpec) -> str:
    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)

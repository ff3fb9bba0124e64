"""Sweep specifications: a YAML grid of environments × algorithms × seeds × hyperparameters.

The smallest spec::

    envs: [Hopper-v5, Walker2d-v5]
    algos: [qntrpo, trpo]
    seeds: [0, 1, 2]
    total_steps: 1000000
    batch_size: 15000          # any train hyperparameter, applied to every cell that accepts it

Overrides nest under an env or an algorithm (written as mappings). An algorithm entry is a *label*: its
``algo`` key says which algorithm it runs (default: the label), so variants sit side by side::

    envs:
      Hopper-v5: {total_steps: 500000}
    algos:
      trpo: {}
      qntrpo: {}
      qntrpo-kl: {algo: qntrpo, final_kl_limit: 0.02}

An env's overrides may nest a mapping under an algorithm label, for that pair only::

    envs:
      CartPole-v1: {total_steps: 80000, qntrpo: {final_kl_limit: 0.05}}

``seeds`` under an env replaces the top level's for that env's cells (a benchmark runs more seeds on
some tasks than on others)::

    envs:
      Hopper-v5: {seeds: 5}
      Swimmer-v5: {}

``preset: NAME`` (at any level) starts a cell from a preset (:mod:`qntrpo.settings.presets`); the spec's values
override it.
Precedence: top level < env < algo < env.algo. ``skip: [label, ...]`` under an env leaves those cells
out. Each cell runs as ``qntrpo train`` into ``DIR/<env>/<label>/seed-<s>/``.
``grid: {name: [values], ...}`` under an algorithm label expands it into one label per point of the grid,
``LABEL--name=value--name=value``; ``qntrpo report`` draws a heatmap over a two-parameter grid::

    algos:
      qntrpo: {grid: {max_radius: [0.05, 0.1, 0.2], batch_size: [2048, 5000, 15000]}}

The peers ``sb3-trpo`` and ``sb3-qntrpo`` (:mod:`qntrpo.integrations.peer`) run with rl-zoo's settings and
take only their label's own keys (and an env's mapping under that label): the zoo's hyperparameters
and, for ``sb3-qntrpo``, its policy step's settings (``max_radius``, ``final_kl_limit``, ...).
``tensorboard: DIR`` (top level) logs every run to TensorBoard under ``DIR/<env>/<label>/seed-<s>``
(``qntrpo train --tensorboard``; a relative DIR is taken from where the sweep is started).

Report settings: ``budgets`` (env steps at which to read the return, default 250k/500k/1M),
``thresholds`` (env → return, for steps-to-threshold) and ``eval_episodes`` (default 10).

A spec may come from elsewhere (``qntrpo unpack`` carries one), so it is read as data: env ids and labels
(grid labels included) are the names of directories and must be safe names (:func:`name_problem`: no
``/`` but a namespaced env id's one, no ``..``, nothing that could climb out of the sweep directory or
read as a flag), and a key given twice in one mapping is refused rather than silently won by the last
one. YAML merge keys (``<<: *anchor``) work as YAML defines them: a key given next to a merge overrides the merged one.
Its size is bounded before it is parsed (:data:`SPEC_LIMIT` bytes, nesting :data:`SPEC_DEPTH` deep,
:data:`SPEC_VALUES` values with its aliases expanded, :data:`CELL_LIMIT` cells), and ``qntrpo unpack`` sets
its paths (:data:`PATH_KEYS`) to null (:func:`without_paths`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..algos import CONFIGS, PEERS
from ..errors import ConfigError
from ..policy.envs import env_directory
from ..settings.config import MAX_SEED
from ..settings.presets import PRESETS, resolve
from ..settings.retired import RETIRED, retired_message, retired_settings

REPORT_KEYS = {"budgets", "thresholds", "eval_episodes"}
CELL_KEYS = {"total_steps", "preset"}
SWEEP_KEYS = {"tensorboard"}
PATH_KEYS = ("tensorboard",)  # the keys whose values are paths (top level), resolved where a sweep starts
SPEC_LIMIT = 2**20  # bytes of a spec file (a benchmark's is some 2 kB)
SPEC_DEPTH = 32  # levels of nesting (a spec nests some 6: envs, an env, a label, a key, a grid, a list)
SPEC_VALUES = 100_000  # YAML values, with every alias expanded (a billion laughs is refused while composing)
CELL_LIMIT = 10_000  # runs a spec may make (env × label × seed, every grid point a label)

# Characters of an env id or a label: a sweep's log file name holds both (logs/<env>-<label>-seed-<s>.log),
# within the 255 bytes a file system allows a name.
NAME_LIMIT = 100
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=+,:\[\] -]*")
NAME_RULE = (
    f"letters, digits and . _ - = + , : [ ] or a space, starting with a letter or digit, at most {NAME_LIMIT} "
    "characters, no '..'"
)


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot be an env id's directory or a label, or None if it can.

    Both name a directory of a sweep (``DIR/<env>/<label>/seed-<s>``), in specs and archives that may come
    from elsewhere, so a name is one plain path component: no ``/`` or ``\\`` (a namespaced Gymnasium id
    such as ``MinAtar/Breakout-v1`` names its directory by :func:`~qntrpo.policy.envs.env_directory`), no NUL or other
    control character, not ``.``, ``..`` or anything holding ``..``, not hidden (a leading ``.``), not
    read as a flag (a leading ``-``), at most :data:`NAME_LIMIT` characters; the characters grid labels
    use (``qntrpo--max_radius=0.1--hidden_sizes=[64, 64]``) are allowed. The answer is a phrase such as
    ``it holds '/'``, for a message that also names the rule (:data:`NAME_RULE`).
    """
    if not isinstance(name, str):
        return f"it is a {type(name).__name__}, not a string"
    if not name:
        return "it is empty"
    if len(name) > NAME_LIMIT:
        return f"it is {len(name)} characters long"
    for character in ("/", "\\", "\0"):
        if character in name:
            return f"it holds {character!r}"
    if ".." in name:
        return "it holds '..'"
    allowed = _NAME.match(name)
    if allowed is None:
        return f"it starts with {name[0]!r}"
    if allowed.end() < len(name):
        return f"it holds {name[allowed.end()]!r}"
    if name.endswith(" "):
        return "it ends with a space"
    return None


NAMESPACE = re.compile(r"[A-Za-z][\w-]*")  # a Gymnasium namespace, the part of an id before its one "/"


def env_name_problem(env: object) -> str | None:
    """Why ``env`` cannot be a spec's env id, or None if it can: its directory
    (:func:`~qntrpo.policy.envs.env_directory`) must be a safe name, and a ``/`` may only follow a namespace."""
    if isinstance(env, str) and "/" in env:
        namespace, _, rest = env.partition("/")
        if not NAMESPACE.fullmatch(namespace) or "/" in rest:
            return "a '/' may only follow a namespace, as in MinAtar/Breakout-v1"
        return name_problem(env_directory(env))
    return name_problem(env)


def check_name(name: object, what: str) -> None:
    """Raise ConfigError, in one line naming ``what`` (e.g. ``label under algos``) and the rule, if ``name``
    is not a safe env id or label (:func:`name_problem`)."""
    problem = name_problem(name)
    if problem is not None:
        raise ConfigError(f"{what} {name!r} is not a safe name ({problem}): it names a directory, so use {NAME_RULE}")


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: Any, first: int, again: int):
        super().__init__(f"key {key!r} given twice")
        self.key, self.first, self.again = key, first, again


class _TooLarge(yaml.YAMLError):
    def __init__(self, problem: str):
        super().__init__(problem)
        self.problem = problem


class SpecLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (PyYAML would keep the last silently),
    and a document nested more than :data:`SPEC_DEPTH` deep (PyYAML composes by recursing) or of more than
    :data:`SPEC_VALUES` values once its aliases are expanded (what anything reading the spec would walk).

    Keys merged in with ``<<: *anchor`` do not count: a key written next to the merge overrides the merged
    one, as YAML defines. The check runs when a mapping is first flattened (PyYAML's merge step, which
    rewrites the mapping's node in place), so it sees each mapping's own keys as written.
    """

    def __init__(self, stream: str):
        super().__init__(stream)
        self._checked: set[int] = set()  # the mapping nodes seen (alive, so their ids stay theirs, while loading)
        self._depth = 0
        self._values: dict[int, int] = {}  # node id → values under it, aliases expanded (nodes alive meanwhile)

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        self._depth += 1
        try:
            if self._depth > SPEC_DEPTH:
                raise _TooLarge(f"is nested more than {SPEC_DEPTH} deep")
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        children: list[Any] = []
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [child for pair in node.value for child in pair]
        self._values[id(node)] = values = 1 + sum(self._values.get(id(child), 1) for child in children)
        if values > SPEC_VALUES:
            raise _TooLarge(f"holds more than {SPEC_VALUES} values, its aliases expanded")
        return node

    def flatten_mapping(self, node: yaml.MappingNode) -> None:
        if id(node) not in self._checked:
            self._checked.add(id(node))
            lines: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge" or not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = self.construct_object(key_node)
                line = key_node.start_mark.line + 1
                if key in lines:
                    raise _DuplicateKey(key, lines[key], line)
                lines[key] = line
        super().flatten_mapping(node)


@dataclass(frozen=True)
class Cell:
    env: str
    label: str
    algo: str
    seed: int
    total_steps: int
    hyperparameters: dict[str, Any] = field(hash=False)  # resolved: the preset's values with the spec's on top
    preset: str | None = None
    tensorboard: str | None = field(default=None, compare=False)  # the spec's TensorBoard root, absolute

    def path(self, root: Path) -> Path:
        return root / env_directory(self.env) / self.label / f"seed-{self.seed}"


@dataclass
class Spec:
    cells: list[Cell]
    budgets: list[int]
    thresholds: dict[str, float]
    eval_episodes: int
    raw: dict[str, Any]

    def run_keys(self) -> list[tuple[str, str, int]]:
        """(env, label, seed) of every cell: the runs a report of this spec shows."""
        return [(c.env, c.label, c.seed) for c in self.cells]


def _all_hyperparameters() -> set[str]:
    names: set[str] = set()
    for cls in CONFIGS.values():
        names.update(cls.field_names())
    return names


def _as_mapping(value: Any, key: str) -> dict[str, dict[str, Any]]:
    if isinstance(value, str):
        value = [value]
    if isinstance(value, list):
        if not value or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"spec key {key} must be a non-empty list of names or a mapping of name → overrides")
        return {v: {} for v in value}
    if isinstance(value, dict) and value:
        out = {}
        for name, overrides in value.items():
            if overrides is None:
                overrides = {}
            if not isinstance(overrides, dict):
                raise ConfigError(f"spec {key}.{name} must be a mapping of overrides, got {overrides!r}")
            out[str(name)] = overrides
        return out
    raise ConfigError(f"spec key {key} is missing or empty: list at least one")


def _check_keys(values: dict[str, Any], where: str, allowed: set[str]) -> None:
    import difflib

    for key in values:
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(f"unknown key {key!r} in {where}{hint}")


def grid_label(label: str, point: dict[str, Any]) -> str:
    """The label of one grid point: ``LABEL--name=value--...``."""
    return label + "".join(f"--{k}={'none' if v is None else v}" for k, v in point.items())


def parse_grid_label(label: str) -> tuple[str, dict[str, Any]]:
    """(base label, the point's values) of a grid label; (label, {}) for any other label."""
    base, *pairs = label.split("--")
    point = {}
    for pair in pairs:
        key, _, text = pair.partition("=")
        point[key] = yaml.safe_load(text)
    return base, point


def _expand_grids(algos: dict[str, dict[str, Any]], hyper: set[str]) -> dict[str, tuple[str, dict[str, Any]]]:
    """label → (base label, overrides), with every ``grid`` expanded into its points."""
    import itertools
    import math

    out = {}
    for label, over in algos.items():
        grid = over.get("grid")
        over = {k: v for k, v in over.items() if k != "grid"}
        if grid is None:
            out[label] = (label, over)
            continue
        if not isinstance(grid, dict) or not grid or not all(isinstance(v, list) and v for v in grid.values()):
            raise ConfigError(f"spec algos.{label}.grid must map hyperparameters to non-empty lists of values")
        _check_keys(grid, f"algos.{label}.grid", hyper)
        if len(out) + math.prod(len(v) for v in grid.values()) > CELL_LIMIT:
            raise ConfigError(f"spec algos.{label}.grid makes more than {CELL_LIMIT} labels: grid fewer values")
        for values in itertools.product(*grid.values()):
            out[grid_label(label, dict(zip(grid, values)))] = (label, over)
    return out


def _strip_retired(raw: dict[str, Any], path: Path, to_run: bool) -> dict[str, Any]:
    """Remove the retired settings (:data:`~qntrpo.settings.retired.RETIRED`) from every level of ``raw`` (of a
    setting that stays, its retired values), refusing them first if the spec is to run and one is not at its
    off value; those that were not, to read it."""
    mappings = [raw]
    for key in ("envs", "algos"):
        if isinstance(raw.get(key), dict):
            for over in raw[key].values():
                if isinstance(over, dict):
                    mappings.append(over)
                    mappings += [v for v in over.values() if isinstance(v, dict)]
    in_use: dict[str, Any] = {}
    for mapping in mappings:
        in_use |= retired_settings(mapping)
        grid = mapping.get("grid")
        grid = grid if isinstance(grid, dict) else {}
        for key in set(grid) & set(RETIRED):
            if not RETIRED[key].values:
                in_use[key] = grid[key]
            else:  # a setting that stays: only a retired value of it in the grid
                points = grid[key] if isinstance(grid[key], list) else [grid[key]]
                in_use |= next((retired_settings({key: v}) for v in points if retired_settings({key: v})), {})
    if in_use and to_run:
        raise ConfigError(f"spec {path}: {retired_message(in_use)}")
    for mapping in mappings:
        for key in RETIRED:
            if key in mapping and (not RETIRED[key].values or retired_settings({key: mapping[key]})):
                del mapping[key]
    return in_use


def _seeds(value: Any, where: str) -> list[int]:
    """A spec's ``seeds`` (a count n for 0 … n−1, or a list) as the list of seeds."""
    if isinstance(value, int) and not isinstance(value, bool):
        value = list(range(value))
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
    ):
        raise ConfigError(f"spec key {where} must be a count or a non-empty list of non-negative integers")
    if max(value) > MAX_SEED:
        raise ConfigError(f"spec key {where} holds {max(value)}, above the largest seed torch takes, {MAX_SEED}")
    return value


def _read(path: Path) -> str:
    """The text of the spec file ``path``, no more than :data:`SPEC_LIMIT` bytes of it read."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(SPEC_LIMIT + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read spec {path}: {exc.strerror}") from None
    if len(data) > SPEC_LIMIT:
        raise ConfigError(f"spec {path} is larger than {SPEC_LIMIT} bytes, more than a spec may be: is it a spec?")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"spec {path} is not UTF-8 text (byte {exc.start}): save it as UTF-8") from None


def _parse(text: str, path: str | Path) -> Any:
    """The YAML value of a spec's ``text`` (:class:`SpecLoader`), each problem refused in one line."""
    try:
        return yaml.load(text, Loader=SpecLoader)
    except _DuplicateKey as exc:
        raise ConfigError(
            f"spec {path} gives the key {exc.key!r} twice in one mapping (lines {exc.first} and {exc.again}): keep one"
        ) from None
    except _TooLarge as exc:
        raise ConfigError(f"spec {path} {exc.problem}, more than a spec is: is it a spec?") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"spec {path} is not valid YAML: {str(exc).splitlines()[0]}") from None


def without_paths(text: str, path: str | Path) -> str:
    """The spec ``text`` with each path it gives (:data:`PATH_KEYS`, e.g. ``tensorboard: ../../x``) set to
    null, as ``qntrpo unpack`` writes a spec from elsewhere: a sweep resolves such a path from wherever it
    is started, so that it could write anywhere. The value's text is replaced in place (the rest of the
    file, comments included, is kept); where that does not read as the same spec less the paths (an
    anchor on the value, a merged key), the spec is written out again from its values."""
    raw = _parse(text, path)
    if not isinstance(raw, dict) or all(raw.get(key) is None for key in PATH_KEYS):
        return text
    wanted = {**raw, **{key: None for key in PATH_KEYS if key in raw}}
    root = yaml.compose(text, Loader=SpecLoader)
    spans = [
        (value.start_mark.index, value.end_mark.index)
        for key, value in (root.value if isinstance(root, yaml.MappingNode) else [])
        if isinstance(key, yaml.ScalarNode) and key.value in PATH_KEYS
    ]
    edited = text
    for start, end in sorted(spans, reverse=True):
        edited = edited[:start] + "null" + edited[end:]
    try:
        if yaml.load(edited, Loader=SpecLoader) == wanted:
            return edited
    except yaml.YAMLError:
        pass
    return yaml.safe_dump(wanted, sort_keys=False)


def load_spec(path: str | Path, to_run: bool = True) -> Spec:
    """Parse and validate a spec file; every cell's configuration is checked before anything runs.

    ``to_run=False`` reads a spec that is only read, never run (a report's, which may have come in an
    archive): env ids are checked as names only, without importing the module a ``module:EnvId`` id names,
    and settings retired since the spec ran are left out rather than refused."""
    from ..policy.envs import check_env_id

    path = Path(path)
    raw = _parse(_read(path), path)
    if not isinstance(raw, dict):
        raise ConfigError(f"spec {path} must be a YAML mapping with keys envs, algos, seeds")
    retired = _strip_retired(raw, path, to_run)  # only a spec read, never run, may carry them
    hyper = _all_hyperparameters()
    _check_keys(raw, f"spec {path}", {"envs", "algos", "seeds"} | REPORT_KEYS | CELL_KEYS | SWEEP_KEYS | hyper)
    envs = _as_mapping(raw.get("envs"), "envs")
    algos = _as_mapping(raw.get("algos"), "algos")
    seeds = _seeds(raw.get("seeds"), "seeds")
    top = {k: v for k, v in raw.items() if k in hyper or k in CELL_KEYS}
    tensorboard = raw.get("tensorboard")
    if tensorboard is not None and not isinstance(tensorboard, str):
        raise ConfigError(f"spec key tensorboard must be a directory path, got {tensorboard!r}")
    board = None if tensorboard is None else str(Path(tensorboard).resolve())
    for label in algos:
        check_name(label, f"spec {path}: the label under algos")
    points = _expand_grids(algos, hyper)
    for label, (base, _) in points.items():
        check_name(label, f"spec {path}: the grid label of algos.{base}")
    cells = []
    directories: dict[str, str] = {}
    for env in envs:
        problem = env_name_problem(env)
        if problem is not None:
            raise ConfigError(
                f"spec {path}: the env id under envs {env!r} is not a safe name ({problem}): it names a "
                f"directory, so use {NAME_RULE}, or a Gymnasium namespace before one '/'"
            )
        other = directories.setdefault(env_directory(env), env)
        if other != env:
            raise ConfigError(
                f"spec {path}: the env ids {other!r} and {env!r} would share the directory {env_directory(env)!r}"
            )
    for env, env_over in envs.items():
        if to_run:
            check_env_id(env)
        _check_keys(env_over, f"envs.{env}", hyper | CELL_KEYS | set(algos) | {"skip", "seeds"})
        env_seeds = _seeds(env_over.pop("seeds"), f"envs.{env}.seeds") if "seeds" in env_over else seeds
        skip = env_over.pop("skip", [])
        if not isinstance(skip, list) or any(label not in algos for label in skip):
            raise ConfigError(f"spec envs.{env}.skip must list algorithm labels of this spec, got {skip!r}")
        pair_overrides = {k: env_over.pop(k) for k in list(env_over) if k in algos}
        for label, over in pair_overrides.items():
            if not isinstance(over, dict):
                raise ConfigError(f"spec envs.{env}.{label} must be a mapping of overrides, got {over!r}")
            _check_keys(over, f"envs.{env}.{label}", hyper | CELL_KEYS)
        for label, (base, algo_over) in points.items():
            if base in skip:
                continue
            algo = algo_over.get("algo", base)
            if algo not in CONFIGS and algo not in PEERS:
                raise ConfigError(
                    f"algos.{base}: unknown algorithm {algo!r}; choose from "
                    f"{', '.join([*CONFIGS, *PEERS])} (or set its algo key)"
                )
            from ..integrations.peer import peer_settings

            peer_keys = peer_settings(algo) if algo in PEERS else set()
            _check_keys(algo_over, f"algos.{base}", hyper | CELL_KEYS | {"algo"} | peer_keys)
            merged = {
                **top,
                **env_over,
                **{k: v for k, v in algo_over.items() if k != "algo"},
                **pair_overrides.get(base, {}),
                **parse_grid_label(label)[1],  # a grid point's values win over every other level
            }
            total = merged.pop("total_steps", None)
            if algo in CONFIGS:
                preset = merged.pop("preset", None)
            else:  # a peer's preset is its label's own, as its other settings are (sb3-qntrpo's step)
                preset = {**algo_over, **pair_overrides.get(base, {})}.get("preset")
                if preset is not None and algo != "sb3-qntrpo":
                    raise ConfigError(f"spec {path}, {env}/{label}: preset is a setting of sb3-qntrpo, not of {algo}")
                if preset is not None and preset not in PRESETS:
                    raise ConfigError(
                        f"spec {path}, {env}/{label}: unknown preset {preset!r}; choose from {', '.join(PRESETS)}"
                    )
            if isinstance(total, bool) or not isinstance(total, int) or total < 1:
                raise ConfigError(f"total_steps for {env}/{label} must be a positive integer, got {total!r}")
            if algo in CONFIGS:
                accepted = set(CONFIGS[algo].field_names())
                given = {k: v for k, v in merged.items() if k in accepted}
                try:
                    params = resolve(preset, algo, env, given)
                    CONFIGS[algo].from_dict({**params, **retired}, retired="ignore" if retired else "refuse")
                except ConfigError as exc:  # a spec names its settings by their keys, not by their flags
                    raise ConfigError(f"spec {path}, {env}/{label}: {exc}") from None
            else:  # a peer keeps its own (rl-zoo) settings; only its label's own keys override them
                own = {**algo_over, **pair_overrides.get(base, {})}
                params = {k: v for k, v in own.items() if k in peer_keys}
            for seed in env_seeds:
                cells.append(Cell(env, label, algo, seed, total, params, preset, board))
            if len(cells) > CELL_LIMIT:
                raise ConfigError(f"spec {path} makes more than {CELL_LIMIT} runs: sweep it in several specs")
    budgets = raw.get("budgets", [250_000, 500_000, 1_000_000])
    thresholds = raw.get("thresholds", {})
    episodes = raw.get("eval_episodes", 10)
    if not isinstance(budgets, list) or not all(isinstance(b, int) and b > 0 for b in budgets):
        raise ConfigError("spec key budgets must be a list of positive step counts")
    if not isinstance(thresholds, dict) or not all(isinstance(v, (int, float)) for v in thresholds.values()):
        raise ConfigError("spec key thresholds must map env ids to returns")
    if not isinstance(episodes, int) or episodes < 1:
        raise ConfigError("spec key eval_episodes must be a positive integer")
    return Spec(cells, budgets, {str(k): float(v) for k, v in thresholds.items()}, episodes, raw)

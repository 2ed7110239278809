"""Reading a sweep's command line: its seeds ("0-9"), its grid (``--grid tau=0.005,0.01``), and checking
every setting of --set, --run-set, --env-set and --grid against the settings' ``VALID`` tables
(tinyrl.settings.Valid) before any folder is made; each point of the grid, and the folder name it gets.
"""

from __future__ import annotations

import itertools
import json
import re

from ..agents import AGENTS
from ..envs import EnvSpec
from ..errors import TinyRLError
from ..presets import preset
from ..settings import Valid
from ..settings_text import parse_value
from ..train import SEED_MAX, SET_BY_CALLER, RunConfig, check_run_with_agent, part_of, setting_tables
from ..train.fit import fit_to_length

SET_BY_SWEEP = SET_BY_CALLER
"""Run settings a sweep sets itself (seeds through --seeds)."""
NOT_IN_SWEEPS = ("stop_at", "stop_at_success")
"""Run settings a sweep refuses: stopping early would end its seeds at different steps, and a sweep
compares its runs step by step (and counts a run done when it reaches its steps)."""


def parse_seeds(text: str) -> list[int]:
    """"0-9" -> [0, 1, …, 9]; "0,3,7" -> [0, 3, 7]; "0-4,10-14" both; each seed an integer in [0,
    SEED_MAX] (tinyrl.train.SEED_MAX: what a checkpoint holds)."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        match = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not match:
            raise TinyRLError(f"--seeds '{text}': expected seeds such as 0-9, 0,3,7 or 0-4,10-14 "
                              f"(non-negative integers), got '{part}'")
        first, last = int(match[1]), int(match[2] if match[2] is not None else match[1])
        if last < first:
            raise TinyRLError(f"--seeds '{text}': the range {part} runs backwards; write {last}-{first}")
        if last > SEED_MAX:
            raise TinyRLError(f"--seeds '{text}': seed {last} is too large; a seed must be an integer in "
                              f"[0, {SEED_MAX}]")
        seeds.extend(range(first, last + 1))
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise TinyRLError(f"--seeds '{text}' names seed(s) {repeated} more than once")
    return seeds


def split_values(text: str) -> list[str]:
    """Split "v1,v2,…" at the commas outside brackets: "[64,64],[256,256]" -> ["[64,64]", "[256,256]"]."""
    parts, depth, current = [], 0, ""
    for char in text:
        depth += {"[": 1, "{": 1, "]": -1, "}": -1}.get(char, 0)
        if char == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += char
    parts.append(current)
    return [p.strip() for p in parts]


def parse_grid(pairs: list[str] | None) -> dict[str, list]:
    """--grid k=v1,v2 … -> {k: [v1, v2]}; each value read as JSON where it parses (numbers, lists,
    true/false/null), else kept as a string, as --set does."""
    grid: dict[str, list] = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise TinyRLError(f"--grid expects key=value1,value2,…, got '{pair}' (e.g. --grid tau=0.005,0.01)")
        key, text = pair.split("=", 1)
        key = key.strip()
        if key in grid:
            raise TinyRLError(f"--grid {key} is given twice; list all its values in one --grid {key}=v1,v2")
        values = [parse_value(v) for v in split_values(text)]
        if "" in values:
            raise TinyRLError(f"--grid {pair}: an empty value (two commas in a row, or one at the end?)")
        if len({json.dumps(v) for v in values}) < len(values):
            raise TinyRLError(f"--grid {pair}: a value is listed twice")
        grid[key] = values
    return grid


FLAGS = {"agent": "--set", "run": "--run-set", "env": "--env-set"}
"""The three parts of a run's settings and the flag that sets each for every run of a sweep."""
ARTICLED = {"agent": "an agent", "run": "a run", "env": "an environment"}


def check_setting(flag: str, key: str, value: object, valid: Valid) -> None:
    """Nothing when ``valid`` (the setting's entry in its VALID table) allows ``value``; else a TinyRLError
    naming the flag, the value and what the setting takes."""
    try:
        valid.check(key, value)
    except ValueError:
        raise TinyRLError(f"{flag} {key}={json.dumps(value, default=str)}: {key} takes {valid.describe()}") from None


def check_settings(algo: str, given: dict[str, dict], grid: dict) -> None:
    """Check every key and value of --set, --run-set and --env-set (``given``: part -> settings) and of
    --grid (any part, by the table that holds its name: ``setting_tables``); -> nothing, or a TinyRLError
    saying what was wrong and what to do."""
    tables = setting_tables(algo)
    for key in SET_BY_SWEEP:
        for where, values in (("--run-set", given.get("run", {})), ("--grid", grid), ("--set", given.get("agent", {}))):
            if key in values:
                raise TinyRLError(f"{where} {key}: a sweep sets {key} itself"
                                  + (" (give seeds with --seeds)" if key == "seed" else ""))
    for key in NOT_IN_SWEEPS:
        if key in given.get("run", {}) or key in grid:
            raise TinyRLError(f"{key}: a sweep trains every run to the same step, so it does not stop runs "
                              "early; drop it (or train single runs with tinyrl train --stop-at)")
    for part, values in given.items():
        flag, table = FLAGS[part], tables[part]
        for key, value in values.items():
            if key not in table:
                other = part_of(tables, key)
                hint = f" ({ARTICLED[other]} setting: use {FLAGS[other]})" if other else ""
                owner = algo if part == "agent" else ("environment" if part == "env" else part)
                raise TinyRLError(f"{flag} {key}: unknown {owner} setting{hint}; known: {sorted(table)}")
            check_setting(flag, key, value, table[key])
    for key, values in grid.items():
        grid_part = part_of(tables, key)
        if grid_part is None:
            raise TinyRLError(f"--grid {key}: unknown setting for {algo}; "
                              + "; ".join(f"{p} settings: {sorted(t)}" for p, t in tables.items()))
        if any(key in values_ for values_ in given.values()):
            raise TinyRLError(f"{key} is given both with --grid and with --set/--run-set/--env-set; keep one")
        for value in values:
            check_setting("--grid", key, value, tables[grid_part][key])


def grid_settings(algo: str, given: dict[str, dict], grid: dict) -> list[dict]:
    """-> one setting per combination of grid values (one "default" without a grid), each {"name": its
    folder name, "agent": …, "run": …, "env": …}: the settings every run shares (``given``), with the
    point's values, each in the part whose table holds its name."""
    tables = setting_tables(algo)
    settings = []
    for values in itertools.product(*grid.values()):
        point = dict(zip(grid, values))
        setting: dict = {"name": setting_name(point)}
        for part in FLAGS:
            setting[part] = {**given.get(part, {}), **{k: v for k, v in point.items() if part_of(tables, k) == part}}
        settings.append(setting)
    names = [s["name"] for s in settings]
    if len(set(names)) < len(names):
        raise TinyRLError(f"two grid points share a folder name: {names}")
    return settings


def check_grid_points(algo: str, env_id: str, settings: list[dict], seed: int, use_preset: bool) -> None:
    """Each setting as its runs will get it (the paper's defaults < the preset < the sweep's values),
    checked by making its two configs, the agent's and the run's (``from_dict``): every value against
    its VALID table and the rules between fields (``check_relations``, e.g. batch_size ≤ buffer_size);
    -> nothing, or a TinyRLError naming the setting. Cheap: no environment and no network is built. What
    only building tells (the environment, the memory a buffer takes, an init_from run that does not fit)
    is checked as the run folders are made (``tinyrl.sweep.folder.create_sweep``)."""
    config_cls = AGENTS[algo][1]
    for s in settings:
        pixels = bool(s.get("env", {}).get("pixels", False))   # from pixels: the pixel preset too, as new_run does
        p = preset(algo, env_id, pixels) if use_preset else {"agent": {}, "run": {}, "env": {}}
        try:
            cfg = config_cls.from_dict({**p["agent"], **s["agent"]})
            spec = EnvSpec(env_id).replace(**{**p["env"], **s.get("env", {})})
            run = RunConfig.from_dict({**p["run"], **s["run"], "algo": algo, "env": spec, "seed": seed})
            check_run_with_agent(run, cfg)
            fit_to_length(algo, run.steps, cfg, run.eval_every, given=set(s["agent"]) | set(s["run"]),
                          preset_keys=set(p["agent"]) | set(p["run"]))     # a warm-up that cannot fit
        except (ValueError, TypeError) as e:
            raise TinyRLError(str(e) if s["name"] == "default" else f"setting {s['name']}: {e}") from None


def setting_name(overrides: dict) -> str:
    """A folder name for one point of the grid: {"tau": 0.01, "hidden": [64, 64]} -> "tau=0.01,hidden=64x64"."""
    if not overrides:
        return "default"
    return ",".join(f"{k}={_value_text(v)}" for k, v in overrides.items())


def _value_text(value) -> str:
    if isinstance(value, (list, tuple)):
        return "x".join(_value_text(v) for v in value)
    if value is None or isinstance(value, bool):
        return json.dumps(value)
    return re.sub(r"[^A-Za-z0-9._+-]", "-", str(value))

"""Training runs, shared by every agent: the loop, evaluation, logging, checkpoints and resuming.

The algorithm is in the agent (``agent.train_step(runner)`` is one pass of its pseudocode's loop body);
this package is the plumbing around it, written once, one idea per file:

    config.py    the run's settings (RunConfig, RESUMABLE, the tables that sort them), building its agent
                 and replay buffer
    fit.py       settings that do not fit the run's length: a warm-up longer than the run, one evaluation
    folder.py    a run folder: its settings (plan_run), making it, reading (and migrating) its config.json,
                 its lock, load_agent
    resume.py    what a resume may change, and when a restart from step 0 loses nothing
    loop.py      train(): restore, then step, log, evaluate and checkpoint
    logs.py      progress.csv and episodes.csv (cut back to the checkpoint on resume), the progress bar
    checks.py    divergence checks: nothing non-finite is ever saved
    signals.py   Ctrl-C and SIGTERM stop the loop after the current step

Runs that survive anything:
  • Every setting is checked (type and range: ``RunConfig.VALID`` and the agent config's ``VALID``) when
    the run is made, before its folder exists.
  • Every file a run rewrites is written atomically (``tinyrl.checkpoint.atomic_write``), and nothing
    non-finite is ever written: before a checkpoint or a policy is saved its arrays are checked, and its
    networks are run on stored data (``checks.check_outputs``); a run that diverged keeps the last good
    checkpoint.
  • A resumed run is the uninterrupted run, bit for bit: the checkpoint holds the agent, the counters,
    the metric sums of the progress row in the making, and the episode in progress as its actions
    (``EnvRunner.state_dict``), replayed on resume to put the simulator back where it was. Rows logged
    after the checkpoint are dropped first. So a run killed at any moment (SIGKILL included) and resumed
    writes the same episodes.csv, progress.csv (but its timing columns) and policy files, byte for byte.
  • ``--resume`` can change only what does not touch the learning state (``RESUMABLE``); anything else
    is an error, never silently ignored. The changes are saved once the checkpoint has loaded.
  • Nothing logged is lost or crossed: a folder without a checkpoint whose logs a restart from step 0
    would overwrite (a finished run, as every results/ folder) is refused, and so is a CSV log with
    another header or an unreadable row before the checkpoint; a run folder is made under its lock, so
    two commands making it at once cannot mix their settings.
"""

from ..evaluate import agent_policy
from .config import (
    BUFFER_SETTINGS,
    RESUMABLE,
    SEED_MAX,
    SET_BY_CALLER,
    RunConfig,
    build,
    check_run_with_agent,
    make_buffer,
    part_of,
    refuse_buffer_settings,
    setting_tables,
)
from .folder import (
    RUN_FILES,
    default_run_dir,
    init_from_run,
    load_agent,
    migrate_config,
    new_run,
    plan_run,
    read_config,
    run_settings,
)
from .logs import EVAL_COLUMNS, GLOSSARY, GOAL_COLUMNS, RUN_COLUMNS, progress_columns
from .loop import train

__all__ = ["BUFFER_SETTINGS", "EVAL_COLUMNS", "GLOSSARY", "GOAL_COLUMNS", "RESUMABLE", "RUN_COLUMNS", "RUN_FILES",
           "SEED_MAX", "SET_BY_CALLER", "RunConfig", "agent_policy", "build", "check_run_with_agent",
           "default_run_dir", "init_from_run", "load_agent", "make_buffer", "migrate_config", "new_run", "part_of",
           "plan_run", "progress_columns", "read_config", "refuse_buffer_settings", "run_settings", "setting_tables",
           "train"]

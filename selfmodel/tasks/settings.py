"""The tasks' settings: ``conf/task/<task>.yaml`` with a run's or a command's overrides, and which tasks a
training run asks for (``tasks.run``, ``tasks.corruptions``).

Checked before any work: a bad task name or key fails before training, not after it.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

TASK_CONF = Path(__file__).resolve().parents[2] / "conf" / "task"
# The tasks' names, the one list every command and check uses.
TASKS = ("trajectory", "damage")


def task_config(task: str, overrides: list[str] = (), values: dict | None = None) -> DictConfig:
    """``conf/task/<task>.yaml`` with nested ``values`` then ``key=value`` overrides merged in; unknown keys
    are refused."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    base = OmegaConf.load(TASK_CONF / f"{task}.yaml")
    base.merge_with({"ckpt_path": None, "out_dir": None, "cache_dir": None})
    OmegaConf.set_struct(base, True)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"argument {item!r} is not key=value")
    try:
        if values:
            base = OmegaConf.merge(base, OmegaConf.create(values))
        return OmegaConf.merge(base, OmegaConf.from_dotlist(list(overrides)))
    except OmegaConfBaseException as err:
        raise ValueError(f"bad override for task {task}: {str(err).splitlines()[0]}") from None



def _names(value) -> list[str]:
    """A list option given as a list, or as one bare name on the command line (``tasks.run=trajectory``)."""
    if value is None:
        return []
    return [str(value)] if isinstance(value, str) else [str(v) for v in value]


def tasks_for_run(run_cfg: DictConfig) -> list[str]:
    """The tasks ``run_cfg.tasks`` asks for in this run: ``tasks.run``, unless ``tasks.corruptions`` lists the
    grid cells (``corruption=`` options) to run them in and this run is not one of them."""
    node = run_cfg.get("tasks") or {}
    names = _names(node.get("run"))
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        raise ValueError(f"tasks.run names unknown task(s) {unknown}; allowed: {', '.join(TASKS)}")
    if not names or node.get("corruptions") is None:
        return names
    cell = run_cfg.get("corruption_name")
    if cell is None:
        raise ValueError(
            "tasks.corruptions selects grid cells by their corruption= preset, but this run has none (its "
            "noise was given directly); use corruption=NAME (conf/corruption/) or tasks.corruptions=null"
        )
    return names if str(cell) in _names(node.get("corruptions")) else []


def configured_task_configs(run_cfg: DictConfig) -> dict[str, DictConfig]:
    """Each task of :func:`tasks_for_run` with its settings: ``conf/task/<task>.yaml`` and ``tasks.<task>``.

    Called before training as well, so a bad task name or key fails before the fit, not after it.
    """
    resolved = OmegaConf.to_container(run_cfg.get("tasks") or {}, resolve=True)
    return {t: task_config(t, values=resolved.get(t) or None) for t in tasks_for_run(run_cfg)}



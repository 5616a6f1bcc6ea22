"""Config values checked by their full key, before any work: keys, types, ranges and the pipeline's own checks.

:func:`check_values` is the part of the config check that any command using the project's config needs (the
whole-run check of train.py / evaluate.py, :mod:`selfmodel.run.config_check`, adds the model kind and the tasks; the
denoiser tuning command uses this alone). It checks that:

1. everything resolves: a mandatory value left at ``???`` (``background=images`` without ``background.dir``)
   or a broken interpolation is named by its full key;
2. no unknown key: the top level has the keys conf/ defines, and every ``_target_`` node may hold only the
   parameters of the class it builds (``+noise.pp=0.1`` is refused, naming ``noise.pp`` and the allowed keys);
3. the ranges of :data:`selfmodel.config.schema.RULES` (``seed=-1``, ``noise.kernel_size=4``,
   ``model.module.lr=0``);
4. every other value has the type its constructor's type hint asks for, for every ``_target_`` node, so a new
   option is type-checked with no entry anywhere;
5. the image pipeline's nodes (noise, background, denoise, segment, the segmenter's grid) and the segmenter's
   network are built once, dry, so their own checks run now; their messages are given the full key.

A low module (only :mod:`selfmodel.config.schema` below it): the classes it checks against are named by the
config's ``_target_`` entries and imported by name, so every layer's command may use it.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
import typing
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

import torch
import yaml
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError, MissingMandatoryValue, OmegaConfBaseException

from selfmodel.config.schema import RULES, field_rule


class ConfigError(ValueError):
    """A config value that cannot run (the message names the full key)."""


CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def known_top_level(conf_dir: Path = CONF_DIR) -> set[str]:
    """The keys a config may hold at the top level: conf/config.yaml's own, one per config group (folder), and
    those the global-package presets set (experiments, pipelines, corruptions). Read from conf/, so a new group
    or preset key is known with no entry here."""
    keys = {"hydra"}
    main = yaml.safe_load((conf_dir / "config.yaml").read_text()) or {}
    keys |= {k for k in main if k != "defaults"}
    keys |= {p.name for p in conf_dir.iterdir() if p.is_dir()}
    for path in conf_dir.rglob("*.yaml"):
        text = path.read_text()
        if "@package _global_" in "\n".join(text.splitlines()[:3]):  # the package header opens the file
            node = yaml.safe_load(text) or {}
            keys |= {k for k in node if k != "defaults"} if isinstance(node, dict) else set()
    return keys


TOP_LEVEL = known_top_level()
#: pipeline nodes built dry (cheap, and their constructors hold the checks)
DRY_RUN = ("noise", "background", "denoise", "segment", "model.evaluation.denoise")
#: ``dict`` parameters whose keys are other classes' parameters (the classes that are importable count), and
#: whether a key none of them takes is refused (strict) or left to the module, which may rename it
NESTED: dict[tuple[str, str], tuple[tuple[str, ...], bool]] = {
    ("selfmodel.ffksm.module.FFKSMModule", "field"): (("selfmodel.ffksm.field.FFKSMField",), True),
    ("selfmodel.ffksm.module.FFKSMModule", "renderer"): (("selfmodel.ffksm.render.SilhouetteRenderer",
                                                          "selfmodel.ffksm.samplers.SphereSampler"), False),
    ("selfmodel.ffksm.module.FFKSMModule", "occupancy"): (("selfmodel.ffksm.occupancy.Occupancy",), True),
    ("selfmodel.ffksm.occupancy.Occupancy", "scoring"): (("selfmodel.ffksm.occupancy.ScoringOccupancy",), True),
}
#: parameters the code passes itself (not config keys)
INJECTED = {"self", "background", "noise", "camera", "pipeline", "logger", "callbacks", "default_root_dir"}


def resolved_tree(cfg: DictConfig) -> dict:
    """``cfg`` resolved to plain containers; a missing or unresolvable value is a :class:`ConfigError` naming it."""
    try:
        return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except MissingMandatoryValue as err:
        key = err.full_key
        raise ConfigError(f"{key} must be set (it has no default): add {key}=VALUE to the command") from None
    except InterpolationResolutionError as err:
        raise ConfigError(f"{err.full_key} cannot be resolved: {str(err).splitlines()[0]}") from None
    except OmegaConfBaseException as err:
        raise ConfigError(f"{getattr(err, 'full_key', '') or 'config'}: {str(err).splitlines()[0]}") from None


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(node, dict):
        return {prefix: node}
    out: dict[str, Any] = {}
    for k, v in node.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out.update(_flat(v, key))
        else:
            out[key] = v
    return out


def _skipped(key: str, skip: tuple[str, ...]) -> bool:
    return any(key == s or key.startswith(f"{s}.") for s in skip)


def _nodes_with_target(node: Any, prefix: str = "", skip: tuple[str, ...] = ()):
    """(dotted key, node) of every dict holding ``_target_``, depth first; none at or below a key of ``skip``."""
    if _skipped(prefix, skip):
        return
    if isinstance(node, dict):
        if "_target_" in node:
            yield prefix, node
        for k, v in node.items():
            yield from _nodes_with_target(v, f"{prefix}.{k}" if prefix else str(k), skip)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _nodes_with_target(v, f"{prefix}[{i}]", skip)


def _import(path: str):
    module, _, name = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError):
        return None


def _unpacked(target: Any, name: str) -> dict[str, inspect.Parameter] | None:
    """The keys of ``**name: Unpack[SomeTypedDict]`` (PEP 692) as keyword parameters with their hints; None for
    a plain ``**kwargs``, which takes any key."""
    try:
        hint = typing.get_type_hints(target.__init__ if isinstance(target, type) else target,
                                     include_extras=True).get(name)
        if typing.get_origin(hint) is not typing.Unpack:
            return None
        keys = typing.get_type_hints(typing.get_args(hint)[0])
    except (NameError, TypeError, AttributeError):
        return None
    return {k: inspect.Parameter(k, inspect.Parameter.KEYWORD_ONLY, annotation=h) for k, h in keys.items()}


def _parameters(target: Any) -> tuple[dict[str, inspect.Parameter], bool] | None:
    """The constructor's named parameters (those of a ``**settings: Unpack[TypedDict]`` too) and whether it takes
    any other ``**kwargs``; None when not inspectable."""
    if isinstance(target, type) and target.__init__ in (object.__init__, torch.nn.Module.__init__):
        return {}, False  # no settings of its own (nn.Module's *args, **kwargs take none)
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return None
    params = {n: p for n, p in sig.parameters.items() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    takes_any = False
    for p in sig.parameters.values():
        if p.kind == p.VAR_KEYWORD:
            keys = _unpacked(target, p.name)
            params.update(keys or {})
            takes_any = takes_any or keys is None
    return params, takes_any


# -- types from type hints ----------------------------------------------------------------------------------
def _split_union(hint: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in hint:
        depth += ch in "[("
        depth -= ch in "])"
        if ch == "|" and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    return parts + [cur.strip()]


def _accepts(token: str, value: Any) -> bool | None:
    """Whether ``value`` fits one type of a hint; None when the token names a type this check does not know."""
    base = token.split("[")[0].strip().strip("'\"")
    if base in ("None", "NoneType"):
        return value is None
    if base == "bool":
        return isinstance(value, bool)
    if base == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if base == "float":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if base in ("str", "os.PathLike", "PathLike", "Path"):
        return isinstance(value, str)
    if base in ("list", "tuple", "Sequence", "typing.Sequence"):
        return isinstance(value, list)
    if base in ("dict", "Mapping"):
        return isinstance(value, dict)
    return None


_WORDS = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string", "None": "null",
          "list": "a list", "tuple": "a list", "Sequence": "a list", "dict": "a mapping"}


def _type_error(key: str, hint: Any, value: Any) -> str | None:
    if value is None:  # null: "derive it" in this project's configs (the rules say where null is not allowed)
        return None
    if not isinstance(hint, str):
        hint = getattr(hint, "__name__", None) or str(hint)
    tokens = _split_union(hint.replace("typing.", "").replace("Optional[", "None | ").rstrip("]")
                          if hint.startswith("Optional[") else hint)
    verdicts = [_accepts(t, value) for t in tokens]
    if any(v is None for v in verdicts) or any(verdicts):
        return None
    words = " or ".join(dict.fromkeys(_WORDS.get(t.split("[")[0].strip(), t) for t in tokens))
    return f"{key} must be {words}, got {value!r}"


def _check_node(key: str, node: dict, target_paths: str | tuple[str, ...], strict: bool = True) -> None:
    """Unknown keys (when ``strict``) and types of a node that builds ``target_paths`` (one class, or several
    that share a node's keys: the union of their parameters)."""
    paths = (target_paths,) if isinstance(target_paths, str) else target_paths
    targets = [t for t in (_import(str(p)) for p in paths) if t is not None]
    if not targets:
        if isinstance(target_paths, str):
            raise ConfigError(f"{key}._target_ names {target_paths!r}, which cannot be imported")
        return  # a nested node whose classes moved: nothing to check against
    params: dict[str, inspect.Parameter] = {}
    takes_any = False
    for target in targets:
        found = _parameters(target)
        if found is None:
            return
        params = {**found[0], **params}
        takes_any = takes_any or found[1]
    names = "/".join(t.__name__ for t in targets)
    for name, value in node.items():
        if name.startswith("_") and name.endswith("_"):
            continue
        full = f"{key}.{name}" if key else name
        if name not in params:
            if takes_any or not strict:
                continue
            allowed = ", ".join(n for n in params if n not in INJECTED) or "none"
            raise ConfigError(f"{full} is not a setting of {names} ({key}); allowed: {allowed}")
        if name in INJECTED and key != "model.module":
            continue
        nested = NESTED.get((paths[0], name))
        if nested is not None and isinstance(value, dict):
            _check_node(full, value, *nested)
            continue
        if isinstance(value, dict) and "_target_" in value:
            continue  # a node of its own, checked on its own
        rule = next((r for r in (field_rule(t, name) for t in targets if dataclasses.is_dataclass(t)) if r), None)
        if rule is not None:  # a settings dataclass says its own range (selfmodel.config.schema.setting)
            if not rule.ok(value):
                raise ConfigError(f"{full} must be {rule.allowed}, got {value!r}")
            continue
        hint = params[name].annotation
        if hint is inspect.Parameter.empty or any(fnmatchcase(full, p) for p in RULES):
            continue  # a rule of the schema, where there is one, decides (it may allow more, e.g. "auto")
        message = _type_error(full, hint, value)
        if message:
            raise ConfigError(message)


def _nullable_keys(tree: dict, skip: tuple[str, ...] = ()) -> set[str]:
    """Full keys of ``_target_`` parameters whose constructor takes None (hinted ``... | None`` or defaulting to
    None): there null means "derive it", whatever a rule shared with other classes says (``data.resolution``
    is null for data read from a file, an integer >= 8 for rendered data)."""
    out = set()
    for key, node in _nodes_with_target(tree, skip=skip):
        target = _import(str(node["_target_"]))
        found = _parameters(target) if target is not None else None
        for name, param in (found[0] if found else {}).items():
            hint = param.annotation if isinstance(param.annotation, str) else str(param.annotation)
            if param.default is None or "None" in hint or "Optional" in hint:
                out.add(f"{key}.{name}" if key else name)
    return out


def _check_rules(flat: dict[str, Any], nullable: set[str] = frozenset(), skip: tuple[str, ...] = ()) -> None:
    """The schema's ranges; null passes where the constructor takes it (``nullable``) or where it is not read
    (below a key of ``skip``: the constructor that would say is not imported)."""
    for key, value in flat.items():
        for pattern, rule in RULES.items():
            if fnmatchcase(key, pattern):
                if value is None and (key in nullable or _skipped(key, skip)):
                    break
                if not rule.ok(value):
                    raise ConfigError(f"{key} must be {rule.allowed}, got {value!r}")
                break


def _with_key(key: str, node: dict, message: str) -> str:
    """``message`` of a constructor of the node at ``key``, with its first bare parameter name made full."""
    if f"{key}." in message:
        return message
    for name in sorted((n for n in node if not n.startswith("_")), key=len, reverse=True):
        pattern = rf"(?<![\w.]){re.escape(name)}\b"
        if re.search(pattern, message):
            return re.sub(pattern, f"{key}.{name}", message, count=1)
        dotted = re.search(rf"\b\w+\.{re.escape(name)}\b", message)  # e.g. "model.lr" for model.module.lr
        if dotted:
            return message.replace(dotted.group(0), f"{key}.{name}", 1)
    return f"{key}: {message}"


def _user_cause(err: BaseException) -> BaseException | None:
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, (ValueError, TypeError, FileNotFoundError, NotADirectoryError)) and not isinstance(
            seen, InstantiationException
        ):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def with_keys(key: str, node: dict, message: str) -> str:
    """``message`` with every bare parameter name of the node at ``key`` made full (each once): the words of an
    operation's own check (``NLM patch_size 3 + search_size 21 ...``) naming the config's keys."""
    for name in sorted((n for n in node if not n.startswith("_")), key=len, reverse=True):
        message = re.sub(rf"(?<![\w.]){re.escape(name)}\b", f"{key}.{name}", message, count=1)
    return message


def _dry_run(key: str, node: Any) -> Any:
    """The object the node at ``key`` builds (None: no ``_target_``); its constructor's refusal named by key."""
    if not isinstance(node, dict) or "_target_" not in node:
        return None
    try:
        return instantiate(OmegaConf.create(node))
    except Exception as err:  # noqa: BLE001 - sorted: user errors get the key, anything else is a bug
        cause = _user_cause(err)
        if cause is None:
            raise
        first = str(cause).strip().splitlines()[0] if str(cause).strip() else type(cause).__name__
        raise ConfigError(_with_key(key, node, first)) from None


def value_at(tree: dict, key: str) -> Any:
    """The value at the dotted ``key`` of a resolved config (None where any part is missing)."""
    node: Any = tree
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def check_values(
    cfg: DictConfig, tree: dict | None = None, extra_top_level: set[str] = frozenset(), skip: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Steps 1-5 of the module docstring: keys, types, ranges and the pipeline's own checks, for a command that
    uses the project's config without training or scoring a model kind (e.g. the denoiser tuning command, whose
    own keys are ``extra_top_level``). The ``_target_`` nodes at or below a key of ``skip`` (nodes the command
    does not build, or checks itself) are neither imported nor built; the ranges still hold there.

    Returns:
        {full key: the object built dry} of the pipeline's nodes (for the combination checks of
        :mod:`selfmodel.config.combinations`)."""
    tree = resolved_tree(cfg) if tree is None else tree
    allowed = TOP_LEVEL | set(extra_top_level)
    unknown = sorted(set(tree) - allowed)
    if unknown:
        raise ConfigError(f"unknown top-level key {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
    # first: a value given once (seed) is named where it was given, not where it lands
    _check_rules(_flat(tree), _nullable_keys(tree, skip), skip)
    for key, node in _nodes_with_target(tree, skip=skip):
        _check_node(key, node, str(node["_target_"]))
    built: dict[str, Any] = {}
    for key in DRY_RUN:
        if not _skipped(key, skip):
            built[key] = _dry_run(key, value_at(tree, key))
    grid = {} if _skipped("model.evaluation.grid", skip) else value_at(tree, "model.evaluation.grid") or {}
    for group in ("backgrounds", "corruptions"):
        for name, node in (grid.get(group) or {}).items():
            built[f"model.evaluation.grid.{group}.{name}"] = _dry_run(f"model.evaluation.grid.{group}.{name}", node)
    module = value_at(tree, "model.module")
    if value_at(tree, "model.kind") == "segmenter" and isinstance(module, dict) and not _skipped("model.module", skip):
        built["model.module"] = _dry_run("model.module", module)
    return {k: v for k, v in built.items() if v is not None}

"""Controllers by name: the built-ins, `package.module:Name`, `path/to/file.py:Name`, and plug-ins.

A controller *spec* is a string:
- a registered name (`cfpc`, `hfpc`, `hfpc-naive`, or one added with `register`);
- `package.module:Name` (importable) or `path/to/file.py:Name` (loaded from the file);
- a name an installed package declares in the entry-point group `cfpc_bench.controllers`.

`Name` is a class (or any callable) that builds a controller (see cfpc_mj.api). When it has a
parameter dataclass, as the attribute `Params` (or the type of its first constructor argument's
default), the controller is built as `Name(params)` and `--param key=value` /
`--controller-config FILE.yaml` are validated against that dataclass's fields; without one it is built
as `Name()` and accepts no parameters.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cfpc_mj.api import ControllerError, controller_channels

ENTRY_POINT_GROUP = "cfpc_bench.controllers"


@dataclass(frozen=True)
class ControllerSpec:
    """A resolved controller. name: label used in cells, traces and reports; factory: builds the
    controller from its params (or from nothing when params_type is None); defaults: the default
    parameters; source: where it came from ('built-in', a module, a file, an entry point)."""

    name: str
    factory: Callable[..., Any]
    params_type: type | None = None
    defaults: Any = None
    description: str = ""
    source: str = "built-in"
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def params(self) -> Any:
        """The parameters with this spec's overrides applied (None when it takes none)."""
        if self.params_type is None:
            return None
        try:
            return dataclasses.replace(self.defaults, **dict(self.overrides))
        except (TypeError, ValueError) as exc:
            raise ControllerError(f"controller {self.name!r}: {exc}") from None

    def build(self) -> Any:
        """A fresh controller instance."""
        try:
            ctrl = self.factory(self.params()) if self.params_type is not None else self.factory()
        except ControllerError:
            raise
        except Exception as exc:  # noqa: BLE001 - a user's constructor failing is a spec error
            raise ControllerError(f"controller {self.name!r} ({self.source}) could not be built: "
                                  f"{type(exc).__name__}: {exc}") from None
        check_controller(ctrl, self.name)
        return ctrl

    def with_overrides(self, overrides: Mapping[str, Any]) -> ControllerSpec:
        """This spec with parameters overridden (values already typed, or strings to parse)."""
        if not overrides:
            return self
        typed = {**self.overrides, **{k: coerce_param(self, k, v) for k, v in overrides.items()}}
        spec = dataclasses.replace(self, overrides=typed)
        spec.params()  # validate now (the dataclass's own checks), not in the middle of a run
        return spec

    def describe_params(self) -> list[tuple[str, str, str, str]]:
        """(name, type, default, doc) per parameter, for `cfpc-bench controllers`."""
        if self.params_type is None:
            return []
        hints = typing.get_type_hints(self.params_type)
        docs = _field_docs(self.params_type)
        return [(f.name, _type_name(hints.get(f.name, Any)), repr(getattr(self.defaults, f.name)),
                 docs.get(f.name, "")) for f in dataclasses.fields(self.params_type)]


_REGISTRY: dict[str, ControllerSpec] = {}
_BUILTINS_DONE = False


def register(name: str, factory: Callable[..., Any], defaults: Any = None, description: str = "") -> None:
    """Register a controller under `name` (a built-in or a user's, at import time of their module)."""
    params_type, defaults = _params_of(factory, defaults)
    _REGISTRY[name] = ControllerSpec(name, factory, params_type, defaults, description or _doc_line(factory))


def registered() -> dict[str, ControllerSpec]:
    """Every registered name (built-ins first) and the installed plug-ins."""
    _register_builtins()
    out = dict(_REGISTRY)
    for ep in _entry_points():
        out.setdefault(ep.name, ControllerSpec(ep.name, _missing, source=f"entry point {ep.value}"))
    return out


def resolve(spec: str, overrides: Mapping[str, Any] | None = None,
            config: str | Path | None = None) -> ControllerSpec:
    """The ControllerSpec a spec string names, with parameters from a YAML config file, then
    `overrides` (strings from `--param key=value` are parsed by the field's type). Raises
    ControllerError with a message for the user."""
    _register_builtins()
    if not isinstance(spec, str) or not spec.strip():
        raise ControllerError("a controller spec must be a name, module:Name or file.py:Name")
    spec = spec.strip()
    if spec in _REGISTRY:
        found = _REGISTRY[spec]
    elif ":" in spec:
        found = _from_target(spec)
    else:
        found = _from_entry_point(spec)
    if config is not None:
        found = found.with_overrides(load_config(config, found))
    return found.with_overrides(overrides or {})


def parse_param_args(items: list[str] | None) -> dict[str, str]:
    """['k=1', 'lam=2'] -> {'k': '1', 'lam': '2'}; raises ControllerError on an item without '='."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ControllerError(f"--param {item!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out


def load_config(path: str | Path, spec: ControllerSpec) -> dict[str, Any]:
    """Parameters from a YAML mapping (key: value) for `spec`."""
    path = Path(path)
    if not path.is_file():
        raise ControllerError(f"controller config not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ControllerError(f"{path} is not valid YAML: {exc}") from None
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ControllerError(f"{path}: the top level must be a mapping of parameter: value")
    try:
        return {str(k): coerce_param(spec, str(k), v) for k, v in raw.items()}
    except ControllerError as exc:
        raise ControllerError(f"{path}: {exc}") from None


def coerce_param(spec: ControllerSpec, key: str, value: Any) -> Any:
    """`value` (a string from the command line, or a YAML value) as the type of field `key`."""
    if spec.params_type is None:
        raise ControllerError(f"controller {spec.name!r} takes no parameters (got {key!r})")
    names = [f.name for f in dataclasses.fields(spec.params_type)]
    if key not in names:
        raise ControllerError(f"unknown parameter {key!r} for controller {spec.name!r}; allowed: "
                              f"{', '.join(names)}")
    hint = typing.get_type_hints(spec.params_type)[key]
    try:
        return _coerce(hint, value)
    except (TypeError, ValueError) as exc:
        raise ControllerError(f"parameter {key!r} of controller {spec.name!r}: {exc} "
                              f"(expected {_type_name(hint)})") from None


def check_controller(ctrl: Any, name: str) -> None:
    """Raise ControllerError unless `ctrl` has callable reset and step (and well-formed channels)."""
    for method in ("reset", "step"):
        if not callable(getattr(ctrl, method, None)):
            raise ControllerError(f"controller {name!r}: {type(ctrl).__name__} has no {method}() method "
                                  "(a controller needs reset(ctx) and step(obs) -> Command)")
    controller_channels(ctrl)


# -- internals ------------------------------------------------------------------------------------
def _register_builtins() -> None:
    global _BUILTINS_DONE
    if _BUILTINS_DONE:
        return
    _BUILTINS_DONE = True
    from cfpc_mj.controllers.presets import presets

    for name, p in presets().items():  # the one preset table: classes, parameters, descriptions
        register(name, p.factory, p.params, p.description)


def _params_of(factory: Callable[..., Any], defaults: Any) -> tuple[type | None, Any]:
    """The parameter dataclass of a factory (its `Params` attribute, or the type of `defaults`) and
    its default instance."""
    if defaults is not None:
        if not dataclasses.is_dataclass(defaults):
            raise ControllerError(f"defaults for {factory!r} must be a dataclass instance")
        return type(defaults), defaults
    ptype = getattr(factory, "Params", None)
    if ptype is None or not dataclasses.is_dataclass(ptype):
        return None, None
    try:
        return ptype, ptype()
    except TypeError as exc:
        raise ControllerError(f"{getattr(factory, '__name__', factory)}.Params needs a default for every "
                              f"field: {exc}") from None


def _from_target(spec: str) -> ControllerSpec:
    target, _, attr = spec.rpartition(":")
    if not attr.isidentifier():
        raise ControllerError(f"controller {spec!r}: {attr!r} after ':' must be a class or function name")
    if target.endswith(".py"):
        module, source = _load_file(Path(target)), f"file {target}"
    else:
        try:
            module = importlib.import_module(target)
        except ImportError as exc:
            raise ControllerError(f"controller {spec!r}: cannot import module {target!r}: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - a user's module failing at import
            raise ControllerError(f"controller {spec!r}: importing {target!r} raised "
                                  f"{type(exc).__name__}: {exc}") from None
        source = f"module {target}"
    factory = getattr(module, attr, None)
    if factory is None:
        names = sorted(n for n, v in vars(module).items() if not n.startswith("_") and isinstance(v, type)
                       and v.__module__ == module.__name__)  # the classes defined there, not imported
        raise ControllerError(f"controller {spec!r}: {target} has no attribute {attr!r}"
                              + (f"; classes there: {', '.join(names)}" if names else ""))
    if not callable(factory):
        raise ControllerError(f"controller {spec!r}: {attr!r} is not a class or function")
    params_type, defaults = _params_of(factory, None)
    return ControllerSpec(attr, factory, params_type, defaults, _doc_line(factory), source)


def _load_file(path: Path) -> types.ModuleType:
    """Import a controller file under a name unique to its resolved path (cached in sys.modules)."""
    if not path.is_file():
        raise ControllerError(f"controller file not found: {path}")
    resolved = path.resolve()
    mod_name = "cfpc_user_" + hashlib.sha1(str(resolved).encode()).hexdigest()[:12]
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, resolved)
    if spec is None or spec.loader is None:
        raise ControllerError(f"cannot load {path} as Python")
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - a user's file failing at import is a spec error
        del sys.modules[mod_name]
        raise ControllerError(f"loading {path} raised {type(exc).__name__}: {exc}") from None
    return module


def _entry_points() -> list[importlib.metadata.EntryPoint]:
    try:
        return list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
    except Exception:  # noqa: BLE001 - a broken installed distribution must not break the built-ins
        return []


def _from_entry_point(name: str) -> ControllerSpec:
    for ep in _entry_points():
        if ep.name == name:
            spec = _from_target(ep.value)
            return dataclasses.replace(spec, name=name, source=f"entry point {ep.value}")
    raise ControllerError(f"unknown controller {name!r}; allowed: {', '.join(registered())} "
                          "(or package.module:Name, or path/to/file.py:Name)")


def _missing(*_: Any) -> Any:
    raise ControllerError("resolve the entry point first (cfpc_mj.controllers.registry.resolve)")


def _coerce(hint: Any, value: Any) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and (value is None or (isinstance(value, str) and value.lower() in ("none", "null"))):
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value)
            except (TypeError, ValueError) as exc:
                errors.append(str(exc))
        raise ValueError("; ".join(errors) or f"cannot convert {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"got {value!r}; allowed: {', '.join(map(str, args))}")
        return value
    if hint is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "on", "false", "0", "no", "off"):
            return value.lower() in ("true", "1", "yes", "on")
        raise ValueError(f"got {value!r}, not a boolean")
    if hint is int:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError(f"got {value!r}, not an integer")
        return int(value)
    if hint is float:
        if isinstance(value, bool):
            raise ValueError(f"got {value!r}, not a number")
        v = float(value)
        if v != v or v in (float("inf"), float("-inf")):
            raise ValueError(f"got {value!r}, not a finite number")
        return v
    if hint is str:
        return str(value)
    if origin in (tuple, list) and isinstance(value, (list, tuple)):
        return origin(value)
    return value


def _type_name(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return " | ".join(map(str, args))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in args)
    return "None" if hint is type(None) else getattr(hint, "__name__", str(hint))


def _doc_line(obj: Any) -> str:
    doc = (getattr(obj, "__doc__", None) or "").strip()
    return doc.splitlines()[0] if doc else ""


def _field_docs(params_type: type) -> dict[str, str]:
    """Per-field text from the dataclass docstring: the sentence after 'name (unit):' or 'name:'."""
    import re

    doc = " ".join((params_type.__doc__ or "").split())
    out: dict[str, str] = {}
    for f in dataclasses.fields(params_type):
        name = rf"(?<![\w.]){re.escape(f.name)}(?: \(([^)]*)\))?"
        m = re.search(name + r": ([^.;]*)", doc)
        # a group sharing one meaning: "m (kg), b (N s/m), k (N/m): target impedance"
        g = m or re.search(name + r"(?:, \w+(?: \([^)]*\))?)+: ([^.;]*)", doc)
        if g:
            out[f.name] = (f"[{g.group(1)}] " if g.group(1) else "") + g.group(2).strip()
    return out

"""The plugin registry: a pluggy PluginManager over the ``rpo`` entry-point group.

Built-in plugins (``rpo_plugins.*``) are declared in rpo's own ``pyproject.toml`` exactly
as a third-party package declares its own, so both travel the same path. A plugin module
that fails to import is recorded by name with the reason and the others still load.

Hooks are called through pluggy (``pm.hook``), so ``pm.add_hookcall_monitoring`` sees
every call. Set ``RPO_DISABLE_PLUGIN_AUTOLOAD=1`` to load no entry points (tests register
their own) and ``RPO_TRACE_PLUGINS=1`` to print every hook call, its implementations and
their results to stderr (datasette's ``DATASETTE_TRACE_PLUGINS``).
"""

from __future__ import annotations

import os
import sys
import traceback
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Callable, Iterable

import pluggy

from . import hookspecs
from .errors import RpoError

KINDS = ("backend", "skill", "sampler", "precondition")
_HOOKS = {
    "backend": "rpo_register_backends",
    "skill": "rpo_register_skills",
    "sampler": "rpo_register_samplers",
    "precondition": "rpo_register_preconditions",
}
ENTRY_POINT_GROUP = "rpo"


@dataclass(frozen=True)
class PluginInfo:
    kind: str
    name: str
    distribution: str
    version: str
    cls: Any = None

    def as_dict(self) -> dict[str, str]:
        return {"kind": self.kind, "name": self.name, "distribution": self.distribution, "version": self.version}

    @property
    def settings_model(self) -> type | None:
        """The plugin's settings model (``cls.Settings``; ``None`` for a backend or a
        plugin that declares none)."""
        from .interfaces import Precondition, Sampler, Skill

        if isinstance(self.cls, type) and issubclass(self.cls, (Skill, Sampler, Precondition)):
            return self.cls.Settings
        return None

    def settings_schema(self) -> dict[str, Any] | None:
        """The JSON schema of the plugin's settings (``None`` without a model)."""
        from .settings import settings_schema

        return settings_schema(self.settings_model)


@dataclass(frozen=True)
class PluginError:
    entry_point: str
    distribution: str
    error: str


class Registry:
    """Plugins by kind and name."""

    def __init__(self, load_entry_points: bool | None = None, plugins: Iterable[Any] = ()):
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        if os.environ.get("RPO_TRACE_PLUGINS"):
            trace_hook_calls(self.pm)
        self.errors: list[PluginError] = []
        self._dist: dict[int, tuple[str, str]] = {}
        if load_entry_points is None:
            load_entry_points = not os.environ.get("RPO_DISABLE_PLUGIN_AUTOLOAD")
        if load_entry_points:
            self._load_entry_points()
        for p in plugins:
            self.register(p)
        self._index: dict[str, dict[str, PluginInfo]] | None = None

    # ---------------------------------------------------------------------- loading

    def _load_entry_points(self) -> None:
        for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = getattr(ep, "dist", None)
            dname = dist.metadata["Name"] if dist is not None else "?"
            dver = dist.version if dist is not None else "?"
            try:
                module = ep.load()
            except Exception as exc:  # a broken plugin must not break the others
                last = traceback.format_exception_only(type(exc), exc)[-1].strip()
                self.errors.append(PluginError(ep.name, dname, f"Error importing plugin {ep.name!r} ({ep.value}): {last}"))
                continue
            if self.pm.is_registered(module):
                continue
            self.register(module, name=f"{dname}:{ep.name}", distribution=(dname, dver))

    def register(self, plugin: Any, name: str | None = None, distribution: tuple[str, str] | None = None) -> None:
        """Register a plugin object (module or instance with hookimpls)."""
        self.pm.register(plugin, name=name)
        self.pm.check_pending()
        self._dist[id(plugin)] = distribution or _guess_distribution(plugin)
        self._index = None

    def _build_index(self) -> dict[str, dict[str, PluginInfo]]:
        index: dict[str, dict[str, PluginInfo]] = {k: {} for k in KINDS}
        for kind, hook in _HOOKS.items():
            impls = getattr(self.pm.hook, hook).get_hookimpls()
            for impl in impls:
                # through pluggy, one plugin at a time: monitoring sees the call, and the
                # classes are known to come from this plugin
                only = self.pm.subset_hook_caller(hook, [i.plugin for i in impls if i.plugin is not impl.plugin])
                try:
                    classes = [cls for result in only() for cls in (result or [])]
                except Exception as exc:
                    self.errors.append(PluginError(impl.plugin_name, "?", f"plugin {impl.plugin_name!r} failed in {hook}: {exc}"))
                    continue
                dname, dver = self._dist.get(id(impl.plugin), ("?", "?"))
                for cls in classes:
                    name = getattr(cls, "name", None)
                    if not isinstance(name, str) or not name:
                        raise RpoError(f"{kind} {cls!r} from {impl.plugin_name} has no 'name' attribute")
                    if name in index[kind]:
                        other = index[kind][name]
                        raise RpoError(f"two {kind} plugins are both named {name!r}: "
                                       f"{other.cls.__module__}.{other.cls.__qualname__} ({other.distribution}) and "
                                       f"{cls.__module__}.{cls.__qualname__} ({dname})")
                    index[kind][name] = PluginInfo(kind, name, dname, dver, cls)
        return index

    @property
    def index(self) -> dict[str, dict[str, PluginInfo]]:
        if self._index is None:
            self._index = self._build_index()
        return self._index

    # ---------------------------------------------------------------------- lookup

    def names(self, kind: str) -> list[str]:
        return sorted(self.index[_kind(kind)])

    def has(self, kind: str, name: str) -> bool:
        return name in self.index[_kind(kind)]

    def get(self, kind: str, name: str) -> type:
        """The class of plugin ``name`` of ``kind``; an unknown name lists what exists."""
        kind = _kind(kind)
        try:
            return self.index[kind][name].cls
        except KeyError:
            avail = ", ".join(self.names(kind)) or "none"
            hint = ""
            broken = [e.entry_point for e in self.errors]
            if broken:
                hint = f"; plugins that failed to load: {', '.join(broken)}"
            raise RpoError(f"unknown {kind} {name!r} (available: {avail}){hint}") from None

    def settings_problems(self, kind: str, name: str, settings: Any, where: str = "") -> list[str]:
        """Problems of ``settings`` for plugin ``name`` of ``kind`` (checked against its
        settings model without creating it), each named by its path below ``where``; empty
        when they are valid or the plugin declares no model."""
        from .settings import settings_problems

        model = self.index[_kind(kind)][name].settings_model if self.has(kind, name) else None
        return [] if model is None else settings_problems(model, settings or {}, where)

    def create(self, kind: str, name: str, **settings: Any) -> Any:
        cls = self.get(kind, name)
        try:
            return cls(**settings)
        except TypeError as exc:
            raise RpoError(f"{kind} {name!r}: bad settings: {exc}") from None

    def plugins(self) -> list[PluginInfo]:
        return [info for kind in KINDS for _, info in sorted(self.index[kind].items())]


def trace_hook_calls(pm: pluggy.PluginManager, stream: Any = None) -> Callable[[], None]:
    """Print every hook call of ``pm`` to ``stream`` (default stderr): the hook, the
    plugins implementing it, and what they returned (or raised). Returns the undo
    function of :meth:`pluggy.PluginManager.add_hookcall_monitoring`."""

    def out(text: str) -> None:
        print(text, file=stream or sys.stderr, flush=True)

    def before(hook_name: str, hook_impls: list, kwargs: dict) -> None:
        args = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
        out(f"rpo hook {hook_name}({args}): {', '.join(i.plugin_name for i in hook_impls) or 'no implementations'}")

    def after(outcome: Any, hook_name: str, hook_impls: list, kwargs: dict) -> None:
        if outcome.exception is not None:
            out(f"rpo hook {hook_name} raised {type(outcome.exception).__name__}: {outcome.exception}")
            return
        results = outcome.get_result()
        shown = [[getattr(c, "__qualname__", repr(c)) for c in r] if isinstance(r, list) else repr(r)
                 for r in (results if isinstance(results, list) else [results])]
        out(f"rpo hook {hook_name} -> {shown}")

    return pm.add_hookcall_monitoring(before, after)


def _kind(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown plugin kind {kind!r}; kinds: {', '.join(KINDS)}")
    return kind


def _guess_distribution(plugin: Any) -> tuple[str, str]:
    module = getattr(plugin, "__name__", None) or type(plugin).__module__
    top = module.split(".")[0]
    for dist_name in metadata.packages_distributions().get(top, []):
        try:
            return dist_name, metadata.version(dist_name)
        except metadata.PackageNotFoundError:
            pass
    return "(local)", "-"


_default: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry loaded from entry points (created on first use)."""
    global _default
    if _default is None:
        _default = Registry()
    return _default

"""Every hook of rpo, declared once; each docstring is the hook's contract.

A plugin is a module (or object) with functions marked ``@rpo_framework.hookimpl`` whose
names match these specs, registered through the ``rpo`` entry-point group::

    [project.entry-points.rpo]
    my_skills = "my_package.plugin"

The ``rpo_register_*`` hooks each return a list of classes; every class carries a unique
``name`` class attribute by which tasks refer to it. Results of all plugins are
concatenated (pluggy calls every implementation); two classes of the same kind with the
same name are refused at start-up with a message naming both.
"""

from __future__ import annotations

import pluggy

PROJECT = "rpo"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def rpo_register_backends() -> list[type]:
    """Return :class:`~rpo_framework.interfaces.Backend` subclasses.

    Each is constructed as ``cls(**task.backend_settings)`` and then given the task through
    ``build_scene(task)``. A backend whose simulator is not installed should still be
    returned; it raises :class:`~rpo_framework.errors.BackendUnavailable` when constructed.
    ``rpo run --gui`` constructs it with ``gui=True`` as well: a backend with a viewer opens
    it (or raises ``BackendUnavailable`` at once where it cannot) and shows what
    ``Backend.draw`` is given; one without a ``gui`` setting refuses ``--gui``.
    """


@hookspec
def rpo_register_skills() -> list[type]:
    """Return :class:`~rpo_framework.interfaces.Skill` subclasses.

    Each is constructed as ``cls(**task.skill_settings.get(name, {}))``. A skill declares
    ``arms`` and ``subgoal_space`` (``"SE2"`` or ``"SE3"``) and may declare
    ``default_preconditions`` (a list of precondition names used when the task gives none).
    """


@hookspec
def rpo_register_samplers() -> list[type]:
    """Return :class:`~rpo_framework.interfaces.Sampler` subclasses.

    Each is constructed as ``cls(**task.samplers.settings.get(name, {}))`` and asked for
    batches: ``sample(cloud, skill, context, n)`` returns up to ``n`` proposals.
    """


@hookspec
def rpo_register_preconditions() -> list[type]:
    """Return :class:`~rpo_framework.interfaces.Precondition` subclasses.

    Each is constructed as ``cls(**settings)`` with the settings a task gives it; its
    ``check(cloud, context)`` returns a result with a reason used in the statistics.
    """

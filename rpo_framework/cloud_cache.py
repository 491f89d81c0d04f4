"""Per-object caches: work done once per observed object cloud and reused on every node.

During planning a node's cloud is the observed (root) cloud moved by
``CloudState.T_from_root``; whatever depends only on the object's shape (a KD-tree, normals
and faces) can be computed once in the root frame and moved with the node.
:class:`RootCache` keys such values by :meth:`~rpo_framework.interfaces.CloudState.root_key`
and keeps the latest few (least recently used first out).

    trees = RootCache(8)
    tree = trees.get(cloud, cKDTree)  # built from the root-frame points on the first call
"""

from __future__ import annotations

import collections
from typing import Callable, Generic, TypeVar

import numpy as np

from .geometry import invert, transform_points
from .interfaces import CloudState

V = TypeVar("V")


class RootCache(Generic[V]):
    """Values computed from an observed object's root-frame cloud, one per
    :meth:`~rpo_framework.interfaces.CloudState.root_key`; at most ``size`` are kept, the
    least recently used is dropped first. The values must depend only on the points (then
    what is kept changes speed, never results)."""

    def __init__(self, size: int = 8):
        if size < 1:
            raise ValueError(f"a RootCache keeps at least one value, got size {size}")
        self.size = size
        self._values: collections.OrderedDict[tuple, V] = collections.OrderedDict()

    def get(self, cloud: CloudState, make: Callable[[np.ndarray], V]) -> V:
        """The value for ``cloud``'s observed object: ``make(root_points)`` on the first
        call (``root_points``: ``cloud.points`` moved back by ``inv(T_from_root)``)."""
        key = cloud.root_key()
        if key in self._values:
            self._values.move_to_end(key)
            return self._values[key]
        value = make(transform_points(invert(cloud.T_from_root), cloud.points))
        self._values[key] = value
        while len(self._values) > self.size:
            self._values.popitem(last=False)
        return value

    def __len__(self) -> int:
        return len(self._values)

    def clear(self) -> None:
        self._values.clear()

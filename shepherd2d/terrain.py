"""The obstacles as the compiled entry points receive them: one argument, packed once.

Perception, the displacements and the hard static geometry of physics all read the
obstacle geometry (:class:`.geometry.ObstacleGeometry`, nineteen fields) and the flock's
route (:class:`.route.RouteField`, eight).  Handed to numba from Python as named tuples
they are typed in Python, about 3 us a call each; spread into their fields they are typed
in C but still cost about 0.15 us a field, and every boundary has to spell the fields out.
A :class:`Terrain` is a numba structref holding both named tuples: a world packs it once
per set of obstacles, and it crosses into compiled code as one object (about 1.3 us),
where ``terrain.geometry`` and ``terrain.route`` are the named tuples again -- the very
arrays the world holds, not copies.  (A jitclass crosses a little faster but cannot be
cached on disk: its numba type is named after the class's address, new in every process.)
"""

from __future__ import annotations

from typing import Any

from numba.core import config, types
from numba.experimental import structref

from .compiled import jit
from .geometry import ObstacleGeometry
from .route import RouteField


@structref.register
class TerrainType(types.StructRef):
    """numba's type of a :class:`Terrain` (its fields typed as the named tuples are)."""

    def preprocess_fields(self, fields: Any) -> tuple[tuple[str, types.Type], ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Terrain(structref.StructRefProxy):
    """The obstacle geometry and the flock's route in one compiled-code object: fields
    ``geometry`` and ``route``, read inside kernels (and, as the same named tuples, from
    Python).  It holds the arrays it was built from: build a new one whenever either named
    tuple is rebuilt."""

    geometry: ObstacleGeometry
    route: RouteField

    def __new__(cls, geometry: ObstacleGeometry, route: RouteField) -> Terrain:
        # A cached kernel builds it (structref's own constructor compiles anew in every
        # process).  With numba off (NUMBA_DISABLE_JIT) the kernels run as Python and read
        # the attributes set here.
        terrain = object.__new__(cls) if config.DISABLE_JIT else _pack(geometry, route)
        terrain.geometry, terrain.route = geometry, route
        return terrain


structref.define_proxy(Terrain, TerrainType, ["geometry", "route"])


@jit()
def _pack(geometry: ObstacleGeometry, route: RouteField) -> Terrain:
    return Terrain(geometry, route)

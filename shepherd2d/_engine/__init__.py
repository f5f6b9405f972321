"""The engine room: the only code that reaches past pymunk's public API.

Private (nothing outside :mod:`shepherd2d.physics` and :mod:`shepherd2d.snapshot` imports
it).  Two jobs, each verified per pymunk release in one table (:mod:`.support`):

* the fast physics path (:mod:`.bulk_io`): bulk body I/O through pymunk's private cffi
  objects and one compiled call stepping every running space of a world, through the C
  calls of :mod:`.native`;
* exact snapshots: the engine's state between steps read into arrays (:mod:`.capture`) and
  written back (:mod:`.restore`) at the struct offsets of :mod:`.layout`, with memory from
  Chipmunk's own allocator (:mod:`.memory`), behind a self-check on live spaces
  (:mod:`.selfcheck`); :mod:`.state` is their Python face.

``python -m shepherd2d._engine --check`` compares :mod:`.layout`'s declarations with the
installed binary's debug information (:mod:`.layout_check`): the mechanical half of the
upgrade checklist in docs/design.md.  Importing any module here works on every platform
pymunk supports; what cannot run refuses in one line (:func:`.selfcheck.snapshot_support`,
:data:`.bulk_io.FAST_AVAILABLE`).
"""

"""Every file format deformap reads or writes, one module per format.

Each module has ``read_<format>`` and, where deformap writes the format, ``write_<format>``; every
write goes through :mod:`deformap.atomic` (a reader never sees half a file) and gives the same
bytes for the same content. Readers name the file, the field (and the line, for text formats) of
any bad input and raise an :class:`~deformap.errors.InputError`.

- :mod:`~deformap.io.map`: the deformap map archive (``.npz``).
- :mod:`~deformap.io.match`: the ranked hypotheses of ``deformap match`` (JSON).
- :mod:`~deformap.io.descriptors`: image descriptors without poses (``.npz``).
- trajectories: :mod:`~deformap.io.tum`, :mod:`~deformap.io.kitti` (poses and times),
  :mod:`~deformap.io.g2o` (2-D pose graphs), :mod:`~deformap.io.csv` (``t,x,y,theta``); their
  shared projection and parsing in :mod:`~deformap.io.poses`, format guessing in
  :mod:`~deformap.io.trajectory`.

A new trajectory format is one new module here with its reader and writer that calls
:func:`deformap.io.trajectory.register_format`: the format table imports every module of this
package, so ``deformap import`` and ``deformap export`` offer it and nothing else changes.
"""

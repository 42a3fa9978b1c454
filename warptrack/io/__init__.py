"""Exporters and result files (import the submodule you need; none is imported here, so
``import warptrack`` stays quick and ``pxr`` is loaded only by :mod:`warptrack.io.usd`'s functions).

- :mod:`~warptrack.io.snapshots`: ``SnapshotRecorder`` (device buffers, no host sync), ``Snapshots``
  (``snapshots.npz``), ``RigidBodyTracks``, von Mises / vertical stress, nodal averages.
- :mod:`~warptrack.io.results`: run-directory file names, ``save_model``/``load_model``,
  ``save_mesh``/``load_mesh``, ``ModelRecord``.
- :mod:`~warptrack.io.usd`: ``write_usd`` (surface per part, time-sampled, Z-up, metres).
- :mod:`~warptrack.io.vtk`: ``write_vtu``, ``write_pvd``, ``write_vtk_series``, ``read_vtu``, ``read_pvd``.
- :mod:`~warptrack.io.abaqus`: ``write_inp``, ``read_inp``, ``model_record_from_deck``.
"""

"""Bins: their shapes, meshes and the catalogue a user names them from (``--bin``).

- :mod:`binpose.bins.mesh`: :class:`TriMesh`, small triangle meshes as numpy arrays.
- :mod:`binpose.bins.shapes`: :class:`BinSpec`, the dataset's six classes
  (:data:`BIN_CLASSES`) and :func:`make_bin_mesh`, shared with the scanner simulator.
- :mod:`binpose.bins.catalogue`: the bin catalogue (built-in classes and the user's bins).
"""

"""Clean static maps: every method as a map cleaner, scored as KTH-RPL/DynamicMap_Benchmark scores them.

- :mod:`~mos4d_bench.maps.runs`: a ``run --export-predictions`` folder read back (sequence, final labels);
- :mod:`~mos4d_bench.maps.accumulate`: scans in the world frame, accumulated into a cleaned and a
  ground-truth map;
- :mod:`~mos4d_bench.maps.metrics`: SA, DA, AA, HA and DynamicMap's voxel downsampling;
- :mod:`~mos4d_bench.maps.dynamicmap`: DynamicMap's folder layout (``pcd/`` scans with the pose in
  VIEWPOINT, ``gt_cloud.pcd``, ``METHOD_output.pcd``);
- :mod:`~mos4d_bench.maps.io`: ``.pcd`` / ``.ply`` files;
- :mod:`~mos4d_bench.maps.clean`: what ``mos4d-bench map`` and ``export-dynamicmap`` run.
"""

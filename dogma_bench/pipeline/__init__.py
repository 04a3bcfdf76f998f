"""The pipeline: recipe -> simulate -> filter -> label -> write, for one sequence or a whole data set.

``build_store`` (Dask, resumable), ``build_sequence`` (one task), ``label_store`` (relabel in
place), ``import_kitti`` (recorded scans through the same DOGMa). docs/architecture.md draws it.
"""

from dogma_bench.pipeline.build import BuildResult, build_store, make_splits, sequence_seed
from dogma_bench.pipeline.kitti import import_kitti
from dogma_bench.pipeline.label import label_store
from dogma_bench.pipeline.sequence import build_sequence

__all__ = ["BuildResult", "build_sequence", "build_store", "import_kitti", "label_store", "make_splits", "sequence_seed"]

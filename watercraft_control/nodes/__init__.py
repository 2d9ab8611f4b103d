"""The control nodes, one per process; one BLAS thread each, as the vision nodes
(``watercraft_vision.nodes``)."""

from watercraft_msgs_py.blas_threads import one_blas_thread

one_blas_thread()

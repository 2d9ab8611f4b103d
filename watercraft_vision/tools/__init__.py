"""The command line and the tools behind it (detect, eval, replay, run, bench).

One BLAS thread for the CLI's process and the node processes it starts, as for the nodes
themselves (why: ``watercraft_vision.nodes``).
"""

from watercraft_msgs_py.blas_threads import one_blas_thread

one_blas_thread()

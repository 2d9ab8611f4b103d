"""The vision nodes, one stage per process (``watercraft_msgs_py.node_main``).

A node's numpy work is many small matrix products a frame (the water model's EM, the
horizon's band sums), and OpenBLAS runs each on a pool of threads, one per core, that spin
between calls: with five nodes on a laptop's cores those threads take the CPU from the other
nodes' work.  Measured on a 2-core machine (`watercraft bench`'s graph, 300 frames of
640x480 at 30 Hz): with the default pool the horizon node took 60 % of a core and 43 ms a
frame and the graph 91 ms end to end; with one thread per process 18 % and 8 ms, 29 ms end
to end.  So one BLAS thread per node process unless the environment already says otherwise.
Set here because a node process imports this package before numpy loads OpenBLAS, which
reads the variable then (``watercraft_vision.tools`` does the same for the CLI).
"""

from watercraft_msgs_py.blas_threads import one_blas_thread

one_blas_thread()

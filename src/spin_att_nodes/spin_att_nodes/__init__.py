"""spin_att: GPS attitude of a spinning sounding rocket (Chiang, Psiaki et al., ION GNSS 2012).

Layout: ``gnss/``, ``attitude/``, ``sim/``, ``earth/``, ``scoring/`` and ``pipeline/`` are the
ROS-free core; ``io/`` reads and writes bags and raw IF; only ``nodes/`` imports rclpy.
"""
import os

__version__ = "0.1.0"

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
"""OpenBLAS runs one thread unless the user says otherwise (set before numpy loads OpenBLAS: every
``spin-att`` command and node imports this package first). spin_att's matrices are small and
``process`` already keeps both cores busy with its worker process; OpenBLAS's own threads spun
against it: on the 60 s flight the main process took 6-8 CPU s more without this, and the smoother
1.1 -> 2.9 s. A user's ``OPENBLAS_NUM_THREADS`` wins; importing spin_att_nodes after numpy changes
nothing."""

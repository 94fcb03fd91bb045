"""spin_att: GPS attitude of a spinning sounding rocket (Chiang, Psiaki et al., ION GNSS 2012).

Layout: ``gnss/``, ``attitude/``, ``sim/``, ``earth/``, ``scoring/`` and ``pipeline/`` are the
ROS-free core; ``io/`` reads and writes bags and raw IF; only ``nodes/`` imports rclpy.
"""
__version__ = "0.1.0"

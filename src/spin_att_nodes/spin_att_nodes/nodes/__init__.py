"""rclpy adapters: the only package that imports rclpy.

Importing it makes the built ``spin_att_msgs`` loadable in this process
(:func:`spin_att_nodes.rosenv.activate`), so nothing has to be sourced first.
"""
from spin_att_nodes.rosenv import activate

activate()

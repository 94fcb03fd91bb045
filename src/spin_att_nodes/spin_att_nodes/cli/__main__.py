"""``python -m spin_att_nodes.cli``."""
from spin_att_nodes.cli import console_main

console_main()

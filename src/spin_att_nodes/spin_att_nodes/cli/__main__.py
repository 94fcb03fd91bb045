"""``python -m spin_att_nodes.cli``."""
import sys

from spin_att_nodes.cli import main

sys.exit(main())

"""A plugin module that ends the process as it is imported (a lab's script left a sys.exit at its end)."""

import sys

sys.exit(0)

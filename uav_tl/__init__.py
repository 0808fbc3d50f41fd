"""uav-tl: adaptive UAV trajectory optimisation in O-RAN.

Pipeline, one subpackage each: cities -> radio maps -> env -> agent -> training.
"""

__version__ = "0.1.0"

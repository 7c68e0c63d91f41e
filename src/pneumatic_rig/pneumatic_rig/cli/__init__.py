"""The ``pneumatic-rig`` command line: one verb per module."""

"""The pytest plugin and the RigRun assertions: a controller against the emulated rig."""

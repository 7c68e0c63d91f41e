"""Running a rig: the model closed loop, lockstep and real-time node graphs, the recorder."""

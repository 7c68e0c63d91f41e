"""The control modes, in a module of their own (no numba): the ROS-free tools read them too."""

#: Controlled variables of :class:`~pneumatic_rig_model.controller.RigController`: the setpoint
#: is a position [m] or a force [N].
MODES = ('position', 'force')
#: Modes of the rig's controller node: :data:`MODES`, or ``open_loop`` (u [-] = the setpoint
#: through the duty-cycle law, no PID).
CONTROLLER_MODES = (*MODES, 'open_loop')
#: The sensor channels (:data:`~pneumatic_rig_model.faults.CHANNELS`' names) the controller
#: samples in each of :data:`CONTROLLER_MODES`: both chamber pressures for the force estimate
#: (:mod:`pneumatic_rig_model.controller`), the position in the others.
MEASURED_CHANNELS = {
    'position': ('position',),
    'force': ('pressure_a', 'pressure_b'),
    'open_loop': ('position',),
}

"""The model wing: what a two-link planar arm is (kinematics, dynamics and their exact derivatives),
knowing nothing of problems or solvers. :class:`~scp_arm.model.base.Manipulator` is the protocol the
rest of the library talks to; :class:`~scp_arm.model.arm.Arm` is the rigid two-link arm."""

"""The simulated world the emulators share: the gripper-camera scene, a kinematic gripper camera
and a simulated human operator."""

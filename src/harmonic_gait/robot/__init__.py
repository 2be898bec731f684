"""Robot: robot files and models, body orientation, whole-body IK.

Turns frames into joint trajectories for a robot (docs/method.md sections 5-7): robot files
naming a MuJoCo model and its legs (:mod:`.robotfile`), the direction-of-motion frame and
body orientation (:mod:`.orientation`), the 18-equation whole-body IK and joint trajectories
(:mod:`.ik`). A generator of robot files from a bare URDF/MJCF belongs here too.
"""

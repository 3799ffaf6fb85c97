"""course_lib: the library behind the robot-dynamics course.

Robots are data (:mod:`course_lib.robot`, files in ``course_lib/data/robots``); kinematics
(:mod:`course_lib.kinematics`) and numeric dynamics (:mod:`course_lib.dynamics`)
take one state or a batch.  SI units and radians everywhere; notation in
``docs/notation.md``.

Public API (one module per textbook concept)
--------------------------------------------
robot           load_robot, Robot, Link, RobotDataError: robots as data, strictly checked
urdf            from_urdf (a URDF's serial chain as a DH robot with base and tool), to_urdf
kinematics      dh_matrix, link_transforms, link_frames, forward_kinematics, geometric_jacobian,
                rpy_angles, rpy_matrix (Son's Euler angles)
model           compile(robot, backend="numba"|"numpy"|"reference"|"generated"): the model object, whose methods
                inverse_dynamics, mass_matrix, coriolis_matrix, coriolis_vector, gravity_vector,
                forward_dynamics, kinetic_energy, potential_energy, friction_torque take one state or a
                batch (drive terms, armature and friction, added on the joint side: docs/friction.md)
dynamics        the same functions with the robot first (the notebooks' functional API);
                reference: the readable numpy algorithms every backend is tested against (backend
                "reference"); dynamics_numpy: the fast pure-numpy path (backend "numpy")
lagrange, newton_euler, grouping, codegen
                symbolic Lagrange-Euler (Son ch. 3) and Newton-Euler (Hoifodt ch. 3) derivations,
                grouped inertial parameters, generated closed forms (``python -m course_lib derive``)
theses          reproductions of the theses: son_closed_form (Son's printed Appendix 7 closed form and
                its errata, read from the thesis text), son_stc (Son's self-tuning-controller tests)
simulate, integrators, chaos
                simulate(model_or_robot, q0, qd0, t_final, torque) (scipy's status codes), the
                integrators, Lyapunov exponents; sources (torque sources, the controller protocol),
                plant (the integrators' view of a model), batch (simulate_batch: many starts at once)
trajectories    Constant, SinusoidalVelocity, Quintic references
controllers     PDGravityCompensation, ComputedTorque
estimation      recursive least squares, shared by adaptive control and identification
adaptive        SelfTuningController (Son ch. 4-5)
identification  regressor, base parameters, exciting trajectories, least squares
viz, widgets, plotting
                the meshcat viewer, joint sliders, matplotlib figures
exercises, grading
                exercise checks; ``python -m course_lib release|grade``
"""
from . import dynamics, kinematics, resources
from .model import Model, compile
from .robot import Link, Robot, RobotDataError, load_robot, robot_files

__version__ = "0.1.0"

__all__ = ["Link", "Robot", "RobotDataError", "load_robot", "robot_files", "kinematics", "dynamics",
           "compile", "Model", "resources", "__version__"]

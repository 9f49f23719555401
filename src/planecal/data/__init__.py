"""Data: touch files and their checks, atomic writes, simulation (inverse kinematics, touch
poses, noise) and the assembly of robot + touches into an identification problem."""

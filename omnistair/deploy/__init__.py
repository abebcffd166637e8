"""The onboard controller (paper Fig. 2 B): policy, perception and supervisor in one 50 Hz loop.

Runtime modules import numpy, onnxruntime and :mod:`omnistair.perception` only (no torch, mujoco or
mjlab), so the same code runs on the robot's computer and in the closed-loop simulation
(:mod:`omnistair.sim.closed_loop`):

* :mod:`~omnistair.deploy.metadata`: what a policy ONNX file must say about itself (joints, gains,
  observation terms, map grid, control dt), read and checked;
* :mod:`~omnistair.deploy.observations`: the observation vector assembled per term as mjlab does;
* :mod:`~omnistair.deploy.policy`: the policy file opened once, its runner (observations -> joint targets,
  by joint name);
* :mod:`~omnistair.deploy.motors`: the G1's motor order and the motor of each joint;
* :mod:`~omnistair.deploy.kinematics`: sole positions from joint angles (the foot frame's support z);
* :mod:`~omnistair.deploy.odometry`, :mod:`~omnistair.deploy.perception`: clouds fused at their
  stamp's pose, maps extracted (and reconstructed by EGAU) every tick, as the policy takes them;
* :mod:`~omnistair.deploy.supervisor`: wait -> damping -> ramp -> hold -> policy, damping on a fault;
* :mod:`~omnistair.deploy.commands`: velocity command sources;
* :mod:`~omnistair.deploy.controller`: one control tick through all of the above;
* :mod:`~omnistair.deploy.report`: what a run reports (percentile summaries, transitions, timelines).
"""

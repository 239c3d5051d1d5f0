"""Closed-loop navigation benchmark (issue #9): the paper's Tables I/II and ablations in simulation.

ROS-free: ``runner.run_trial(make_trial(scenario, seed, method, BenchConfig()))`` drives the
simulator (``splatblox_ros.sim``) in closed loop with the same cores the nodes use, in simulated
time; ``suite`` runs tables of trials, ``report`` writes markdown, JSON and figures. The CLI is
``splatblox-navbench`` (``splatblox_ros.tools.navbench``).
"""

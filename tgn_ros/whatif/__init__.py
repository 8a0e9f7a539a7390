"""Counterfactual predictions (paper 4.4, offline): forced interactions and lights, joint
interaction scenarios (``counterfactual``), and their text form (``counterfactual_specs``).

May import the model, the predictor and the scene; never ROS, jobs or benchmarks.
"""

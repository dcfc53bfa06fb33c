"""Adapters for environments the project did not write: a task, state function and encoders each.

``frozen_lake`` and ``toy_text`` need only Gymnasium; ``minigrid`` needs the optional
``minigrid`` extra (``pip install 'action-priors[minigrid]'``) and is imported explicitly.
"""

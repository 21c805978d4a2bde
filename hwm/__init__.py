"""hwm: a Hierarchical World Model (H-WM) for long-horizon robot manipulation.

The package is laid out by architecture:

- ``hwm.logic``   symbolic layer: PDDL domain, states, actions, planner, text codec, metrics
- ``hwm.tasks``   the task suite (LIBERO-LoHo, short training tasks) and a random problem generator
- ``hwm.sim``     the built-in MuJoCo tabletop simulator, predicate classifiers, scripted expert
"""

__version__ = "0.1.0"

"""hwm: a Hierarchical World Model (H-WM) for long-horizon robot manipulation.

The package is laid out by architecture, in layers that import only downwards (docs/architecture.md;
tests/test_import_graph.py keeps it so):

- ``hwm.logic``       symbolic layer: PDDL domain, states, actions, planner, text codec, metrics
- ``hwm.tasks``       the task suite (LIBERO-LoHo, short training tasks) and a random problem generator
- ``hwm.sim``         the built-in MuJoCo tabletop simulator, predicate classifiers, scripted expert
- ``hwm.data``        datasets of expert demonstrations and chain-of-thought traces
- ``hwm.models``      the learned components (logical and visual world models, encoder, state estimator, VLA)
- ``hwm.training``    their training loops
- ``hwm.runtime``     the hierarchical controller and the methods it runs
- ``hwm.evaluation``  the benchmark harness, its reports and the per-component evaluations
- ``hwm.cli``         the ``hwm`` command line

``hwm.errors``, ``hwm.seeds``, ``hwm.parallel``, ``hwm.configs``, ``hwm.fileio`` (atomic writes) and
``hwm.provenance`` (what made an output folder) are shared by every layer.
"""

__version__ = "0.3.0.dev0"

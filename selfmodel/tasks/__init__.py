"""Downstream tasks of the self-model, as FFKSM does them: trajectory following and damage detection/recovery.

``selfmodel.tasks.trajectory`` and ``selfmodel.tasks.damage`` hold the pieces; ``selfmodel.tasks.run`` runs each
task on a model in hand (``run_trajectory``, ``run_damage``) or from a checkpoint (``python -m selfmodel.tasks``).
"""

"""Downstream tasks of the self-model, as FFKSM does them: trajectory following and damage detection/recovery.

``trajectory`` and ``damage`` hold the pieces; ``settings`` reads each task's settings (``conf/task/``) and which
tasks a run asks for; ``runners`` runs a task on a model in hand (``run_trajectory``, ``run_damage``,
``run_configured_tasks``); ``figures`` draws them; ``command`` runs one from a checkpoint
(``python -m selfmodel.tasks``).
"""

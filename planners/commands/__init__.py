"""The ``ej-gym`` subcommands that live in ``planners``, registered through the ``ej_gym.commands``
entry-point group of this project's pyproject (so ``ej_gym`` never imports ``planners``).

- ``ej-gym compare`` (:mod:`planners.commands.compare`): :func:`planners.compare.main`.
- ``ej-gym train`` (:mod:`planners.commands.train`): :func:`planners.training.train`.

Each module holds ``add_parser(subparsers)``; importing it imports nothing heavy (the command's
own modules are imported when it runs).
"""

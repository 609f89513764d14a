"""The learners, a folder per family, one algorithm a file.

* :mod:`drive_il.algos.base` -- the learner contract (configs, ``train``, ``Result``, ``Demos``).
* :mod:`drive_il.algos.registry` -- one line per learner; the CLI, the bench and the loader read it.
* :mod:`drive_il.algos.cloning` -- behavioral cloning and DAgger (policies from expert actions).
* :mod:`drive_il.algos.reward` -- apprenticeship learning, MaxEnt IRL and the other reward
  learners (a learned reward drives the planner).
* :mod:`drive_il.algos.peers` -- the imitation library's learners on the same data.
* :mod:`drive_il.algos.example` -- the README's example learner.

Modules are light to import (torch, the simulator and imitation load inside functions).
"""

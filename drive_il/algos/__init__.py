"""Imitation learners, one folder a family, one algorithm a file
(:data:`drive_il.algos.registry.LEARNERS` lists them; :mod:`drive_il.algos.base` is the contract).

* :mod:`drive_il.algos.cloning` -- behavioral cloning and DAgger (Ross, Gordon & Bagnell 2011).
* :mod:`drive_il.algos.peers` -- the imitation library's BC, DAgger and GAIL on the same data.
* :mod:`drive_il.algos.train_cli` -- the ``drive-il train ...`` commands of the learners not yet
  on the contract.

Modules are imported on demand (the imitation library is slow to import).
"""

"""Imitation learners, one algorithm a file.

* :mod:`drive_il.algos.bc` -- behavioral cloning (an MLP over any observation type).
* :mod:`drive_il.algos.dagger` -- DAgger (Ross, Gordon & Bagnell 2011) with a beta mixture.
* :mod:`drive_il.algos.peers` -- the imitation library's BC and DAgger on the same data.
* :mod:`drive_il.algos.train_cli` -- the ``drive-il train ...`` commands.

Modules are imported on demand (the imitation library is slow to import).
"""

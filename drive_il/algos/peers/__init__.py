"""The imitation library's learners (imitation 1.0.1) on exactly the data and observations ours
get: behavioral cloning (:mod:`~drive_il.algos.peers.bc`), DAgger with our planner expert
(:mod:`~drive_il.algos.peers.dagger`) and GAIL (:mod:`~drive_il.algos.peers.gail`); what they
share is in :mod:`~drive_il.algos.peers.common`."""

"""Peers: the NMPC's per-slot NLP written in do-mpc and in rockit (optional extra ``peers``).

:mod:`comparisons.experiments.peers.stages` cuts the NLP of :mod:`covert_nmpc.nmpc` into one-slot
CasADi functions (the exact slot map, the registered constraint specs' rows, the
objective terms' surrogates), so that both peers state the same problem with their own
modelling layer: :mod:`comparisons.experiments.peers.dompc_peer` (a discrete-time do-mpc model) and
:mod:`comparisons.experiments.peers.rockit_peer` (a rockit ``Ocp`` with ``set_next``). The benchmark is
:mod:`comparisons.benchmarks.bench_peers`; docs/nmpc.md ("Peers") shows its table.
"""

"""The results wing: :class:`~.result.Result` and its records, states between the nodes
(:mod:`.flow_interpolant`), the verification (:mod:`.verify`) and the gate that makes a solver's
answer a Result (:mod:`.finalize`).
"""

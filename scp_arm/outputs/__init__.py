"""The outputs wing: the report (:mod:`.report`, :mod:`.report_text`, :mod:`.report_figures`),
figures (:mod:`.plotting`, :mod:`.workspace_plots`), convexity verdicts, the bench and its CasADi
peers, the Pareto front and sweeps.
"""

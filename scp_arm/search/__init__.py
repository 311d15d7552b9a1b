"""The search wing: the global search over starts (:mod:`.global_search`), its screen
(:mod:`.screen`), settings (:mod:`.settings`) and distinct optima (:mod:`.optima`). The narrative
and the measurements behind it: ``scp_arm/docs/search.md``.
"""

"""The planning service: the two-step planner (:mod:`.planner`) and its entry points for a loaded profile
(:mod:`.service`: the finger model named by the profile, a JSON-ready plan, the angles it commands)."""

"""The missions that ship with ltlfbt, as data: ``keydoor.toml`` (Ψ^KD) and ``c2h.toml`` (Ψ^C2H).

A package only so that an installed ltlfbt carries them: ``bt_engine.mission.shipped_missions``
finds them with importlib.resources, and ``ltlfbt compile keydoor`` works from any directory.
"""

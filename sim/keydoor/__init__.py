"""The Fetch key-door task: layout and predicates (``layout``), the ManiSkill env (``env``).

Importing ``sim.keydoor.env`` registers ``FetchKeyDoor-v1`` with ManiSkill;
``sim.keydoor.env.make_env()`` makes one. ``layout`` imports no simulator.
"""

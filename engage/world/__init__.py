"""The world a robot learns in: scenarios, their TOML files, arrivals and exact baselines.

- :mod:`engage.world.scenario` -- :class:`~engage.world.scenario.Scenario`: the positions, the
  time and distance domains, the ground-truth success surfaces and the arrival rate (Sec. III-C);
- :mod:`engage.world.scenario_file` -- reading and writing scenario files (TOML), validated field
  by field; the built-in scenarios (``scenarios/*.toml``: ``paper`` and the others);
- :mod:`engage.world.arrivals` -- the non-homogeneous Poisson process by thinning (Eqs 13-15);
- :mod:`engage.world.baselines` -- the exact random and optimal success rates, by quadrature;
- :mod:`engage.world.family` -- a seeded family of generated worlds, for results that should hold
  beyond one world.

Start with :func:`engage.world.scenario_file.load_scenario` (also ``engage.load_scenario``).
"""

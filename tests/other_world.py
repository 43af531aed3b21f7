"""The second world of the test suite: a promise made for the paper's world is tested here too."""

#: A world unlike the paper's: four positions, a 16-hour day from 6 h, distances 0.5-4 m.
OTHER_WORLD_TOML = """
name = "other"
[domain]
time_h = [6.0, 22.0]
distance_m = [0.5, 4.0]
[arrivals]
rate_unit_s = 30.0
knots_h = [6.0, 14.0, 22.0]
rates = [0.08, 0.2, 0.08]
[[positions]]
name = "door"
bumps = [{peak = 0.6, time_h = 9.0, distance_m = 1.5, time_width_h = 3.0, distance_width_m = 1.0}]
[[positions]]
name = "lift"
bumps = [{peak = 0.3, time_h = 15.0, distance_m = 3.0, time_width_h = 4.0, distance_width_m = 1.0}]
[[positions]]
name = "cafe"
bumps = [{peak = 0.5, time_h = 19.0, distance_m = 2.0, time_width_h = 2.0, distance_width_m = 0.8}]
[[positions]]
name = "desk"
bumps = [{peak = 0.2, time_h = 12.0, distance_m = 1.0, time_width_h = 6.0, distance_width_m = 2.0}]
"""

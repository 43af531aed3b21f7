"""engage on a real robot: an online learner with crash-safe state, a CLI and an HTTP service.

* :class:`~engage.robot.learner.Learner` -- ``position`` / ``approach`` / ``outcome`` /
  ``abandon`` on a strategy living in a state folder (event log + snapshots, no pickle).
* :mod:`engage.robot.core` -- the deterministic decision machine the learner persists.
* :mod:`engage.robot.people` -- simulated people that drive a learner as the simulator would.
* :mod:`engage.robot.service` -- ``engage serve``: the learner over HTTP (FastAPI), with the
  operator page of :mod:`engage.robot.page` drawn from :mod:`engage.robot.views`;
  :mod:`engage.robot.client` is its Python client.
* :mod:`engage.cli.robot` -- ``engage robot ...``; :mod:`engage.robot.verify` -- replay and
  compare a whole folder; :mod:`engage.bench.robot` -- ``engage bench --robot``;
  :mod:`engage.robot.demo` -- servers forked warm, killed and restarted (notebook 07).
"""

from engage.robot.core import RobotCore
from engage.robot.learner import Learner

__all__ = ["Learner", "RobotCore"]

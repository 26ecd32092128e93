"""The world of a scenario, simulated or played from a recording, behind one small interface.

The world process and the in-process lockstep run (:mod:`swarm.experiments.offline`) both go
through :class:`World`, so a recorded run is the same loop as a simulated one: ``initial()``, then
per tick ``truth(state)``, ``senses(state)`` (faults applied) and ``step(state, cmds)``. Pure.
"""

from __future__ import annotations

from sim_world.core import Array, WorldParams, WorldState, initial_state, step
from sim_world.recorded import RecordedWorld, recorded_truth
from sim_world.wire import sense_messages, truth_message
from swarm.faults import delivered_senses
from swarm.messages import Sense, Truth
from swarm.scenario import Scenario


class World:
    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.p = WorldParams.from_scenario(sc)
        self.recorded = RecordedWorld.make(sc) if sc.world.recording is not None else None
        self._known_aps = sc.world.recording is not None and sc.world.recording.aps is not None

    def initial(self) -> WorldState:
        return self.recorded.state(0) if self.recorded is not None else initial_state(self.p)

    def resume(self, journaled: WorldState) -> WorldState:
        """A journaled state as the world goes on from it (a recording's state is its tick's)."""
        return self.recorded.state(journaled.tick) if self.recorded is not None else journaled

    def truth(self, s: WorldState) -> Truth:
        if self.recorded is not None:
            return recorded_truth(s, self.p, self._known_aps)
        return truth_message(s, self.p)

    def senses(self, s: WorldState) -> list[Sense]:
        """The senses the world publishes at ``s.tick`` (a recording's robots with readings there)."""
        raw = self.recorded.senses(s.tick) if self.recorded is not None else sense_messages(s, self.p)
        return delivered_senses(raw, self.sc, s.tick)

    def dropped(self, tick: int, published: int) -> int:
        """Senses of ``tick`` the fault model withheld (a recording's silent robots are not drops)."""
        expected = len(self.recorded.senses(tick)) if self.recorded is not None else len(self.p.robot_ids)
        return expected - published

    def step(self, s: WorldState, cmds: Array) -> WorldState:
        """The next state under ``cmds`` ((N, 2) linear and angular speed per robot)."""
        if self.recorded is not None:
            return self.recorded.state(min(s.tick + 1, self.sc.ticks - 1))  # nobody steers a recording
        return step(s, cmds, self.p)

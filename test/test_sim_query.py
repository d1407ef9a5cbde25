"""SimParameterQuery (walker_daq/bags/sim_query.py): the recorder's questions to the simulator, without DDS.

GetParameters answers nothing when one requested name is unset: the always-set names go in one request, the
optional ones one by one, a short answer to a group splits it; unanswered requests are asked again after
retry_s (at most max_tries); answers are handed on when they change; a new trial starts over.
"""

from walker_daq.bags.sim_query import SimParameterQuery


class FakeSim:
    def __init__(self, values, unset=(), silent=False):
        self.values, self.unset, self.silent = values, set(unset), silent
        self.requests = []
        self.pending = []

    def send(self, names, done):
        self.requests.append(list(names))
        if self.silent:
            self.pending.append((names, done))
            return
        if any(n in self.unset for n in names):
            done([])  # GetParameters: no values at all
        else:
            done([self.values[n] for n in names])


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_one_group_then_optional_names_one_by_one():
    sim = FakeSim({"params": "table5_1", "model": "impact", "walker.leg_mass": 5.0}, unset=["initial_state"])
    q = SimParameterQuery(sim.send, names=["params", "model"], optional=["initial_state", "walker.leg_mass"])
    q.ask()
    assert sim.requests == [["params", "model"], ["initial_state"], ["walker.leg_mass"]]
    assert q.poll() == {"params": "table5_1", "model": "impact", "initial_state": None, "walker.leg_mass": 5.0}
    assert q.poll() is None  # nothing new
    q.ask()
    assert len(sim.requests) == 3  # everything answered: nothing asked again


def test_a_short_answer_splits_the_group():
    sim = FakeSim({"params": "p"}, unset=["model"])
    q = SimParameterQuery(sim.send, names=["params", "model"], optional=[])
    q.ask()
    q.ask()
    assert sim.requests == [["params", "model"], ["params"], ["model"]]
    assert q.poll() == {"params": "p", "model": None}


def test_unanswered_requests_are_asked_again_after_the_retry_period_up_to_max_tries():
    clock = Clock()
    sim = FakeSim({}, silent=True)
    q = SimParameterQuery(sim.send, names=["params"], optional=[], retry_s=3.0, max_tries=2, clock=clock)
    q.ask()
    assert q.poll() is None and q.asked
    clock.t = 3.5
    q.poll()
    assert not q.asked  # due again
    q.ask()
    clock.t = 7.0
    q.poll()
    assert q.asked  # max_tries reached: no more questions
    names, done = sim.pending[0]
    done(["late"])  # a late answer still counts
    assert q.poll() == {"params": "late"}


def test_a_new_trial_asks_everything_again():
    sim = FakeSim({"params": "a"})
    q = SimParameterQuery(sim.send, names=["params"], optional=[])
    q.ask()
    assert q.poll() == {"params": "a"}
    sim.values["params"] = "b"
    q.restart()
    q.ask()
    assert q.poll() == {"params": "b"}

"""The network section of a fleet scenario: the emulated links' delays and losses, the agents'
real links in the cluster, partitions."""

from __future__ import annotations

from pydantic import Field, model_validator

from supervisor.scenario.section import Section


class Delay(Section):
    dist: str = Field("uniform", pattern="^(uniform|normal|pareto|constant)$")
    low: float = Field(0.0, ge=0)
    high: float = Field(0.0, ge=0)


class BurstSpec(Section):
    """Gilbert-Elliott burst loss: transition probabilities per packet, loss in each state."""

    p_gb: float = Field(ge=0, le=1)
    p_bg: float = Field(ge=0, le=1)
    loss_good: float = Field(0.0, ge=0, le=1)
    loss_bad: float = Field(1.0, ge=0, le=1)


class LinkSpec(Section):
    """Either one directed link's emulated settings (from, to), overriding the network's defaults,
    or an agent's real link in `dnmpc cluster up` (agent): its interface goes down over each
    ``cut`` interval of simulated time, and tbf caps it at ``bandwidth_kbit`` (decisions D26)."""

    src: int | None = Field(None, alias="from")
    dst: int | None = Field(None, alias="to")
    delay: Delay | None = None
    loss: float | None = Field(None, ge=0, le=1)
    burst: BurstSpec | None = None
    down: list[list[float]] = Field(default_factory=list)  # [[start, end], ...] s
    agent: int | None = None
    cut: list[list[float]] = Field(default_factory=list)  # [[start, end], ...] s
    bandwidth_kbit: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _kind(self):
        emulated = self.delay, self.loss, self.burst, self.down or None
        if self.agent is None:
            if self.src is None or self.dst is None:
                raise ValueError("a link needs from and to (an emulated link) or agent (a real one)")
            if self.cut or self.bandwidth_kbit is not None:
                raise ValueError("cut and bandwidth_kbit belong to an agent's real link: agent = I, no from/to")
        elif self.src is not None or self.dst is not None or any(v is not None for v in emulated):
            raise ValueError(f"agent {self.agent}'s real link takes only cut and bandwidth_kbit "
                             "(from/to, delay, loss, burst, down are an emulated link's)")
        for k, iv in enumerate(self.cut):
            if len(iv) != 2 or not 0 <= iv[0] < iv[1]:
                raise ValueError(f"cut.{k}: expected [start, end] with 0 <= start < end, got {iv}")
            if k and iv[0] < self.cut[k - 1][1]:
                raise ValueError(f"cut.{k}: {iv} starts before the previous cut ends")
        return self


class Partition(Section):
    """From start to end, packets cross only within a group."""

    start: float = Field(ge=0)
    end: float = Field(gt=0)
    groups: list[list[int]] = Field(min_length=2)


class Network(Section):
    v_max: float = Field(gt=0)  # Delta_bar = r_min / v_max [5.23] unless threshold is given
    threshold: float | None = Field(None, gt=0)
    delay: Delay = Field(default_factory=Delay)
    loss: float = Field(0.0, ge=0, le=1)  # independent random loss per packet
    burst: BurstSpec | None = None  # on every link unless a link says otherwise
    links: list[LinkSpec] = Field(default_factory=list)
    partitions: list[Partition] = Field(default_factory=list)

"""The run progress bar (tqdm): simulated time, wall time, events per second, energy drift."""

import sys

from tqdm import tqdm


class Progress:
    """A tqdm bar over simulated picoseconds; ``disable`` turns it off (``--quiet``)."""

    def __init__(self, total_ps, disable=False, stream=sys.stderr):
        self.bar = tqdm(total=total_ps, unit="ps", disable=disable, file=stream,
                        bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} ps [{elapsed}<{remaining}"
                                   "{postfix}]", dynamic_ncols=True, mininterval=0.5)

    def update(self, time_ps, events_per_s, drift):
        self.bar.set_postfix_str(f"{events_per_s:.3g} events/s, dE/|E0| {drift:+.2e}",
                                 refresh=False)
        # the run's time is a sum of steps: it may pass the total by round-off (tqdm warns)
        self.bar.update(min(time_ps, self.bar.total) - self.bar.n)

    def close(self):
        self.bar.close()

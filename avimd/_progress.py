"""The run progress bar (tqdm): simulated time, wall time, events per second, temperature and
energy drift (or, with a thermostat, no drift: the energy is not conserved)."""

import sys

from tqdm import tqdm


class Progress:
    """A tqdm bar over simulated picoseconds; ``disable`` turns it off (``--quiet``)."""

    def __init__(self, total_ps, disable=False, stream=sys.stderr):
        self.bar = tqdm(total=total_ps, unit="ps", disable=disable, file=stream,
                        bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} ps [{elapsed}<{remaining}"
                                   "{postfix}]", dynamic_ncols=True, mininterval=0.5)

    def update(self, time_ps, events_per_s, drift, temperature_K=None):
        parts = [f"{events_per_s:.3g} events/s"]
        if temperature_K is not None:
            parts.append(f"T {temperature_K:.4g} K")
        if drift is not None:
            parts.append(f"dE/|E0| {drift:+.2e}")
        self.bar.set_postfix_str(", ".join(parts), refresh=False)
        # the run's time is a sum of steps: it may pass the total by round-off (tqdm warns) or
        # end short of it (a bar that never fills)
        total = self.bar.total
        done = total if abs(time_ps - total) <= 1e-9 * total else min(time_ps, total)
        self.bar.update(done - self.bar.n)

    def close(self):
        self.bar.close()

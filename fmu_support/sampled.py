"""The exchange rule of a sampled-data block: the control laws and the TDE buffer."""
from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence

from fmu_support.block import Block, Slave, all_finite, refusing, require_finite
from fmu_support.grid import TOLERANCE

_NONE: frozenset[int] = frozenset()
_isfinite = math.isfinite


class SampledBlock(Block):
    """Exchange rule of a sampled-data block with sample period h (parameter ``sample_period``).

    Sample k is taken at t_k = t0 + k h (t0: the start time of setupExperiment); its
    outputs hold over [t_k, t_{k+1}].

    - Outputs and their dependencies: each output declares the inputs it depends on
      (ModelStructure). After ``doStep(t_k, h)`` every output holds its value of sample k.
      An output moves to the next sample when one of its declared inputs is set (to any
      value, the same included); from then on it is a function of the committed state and
      those inputs. Setting an input that an output does not declare never changes it.
      Reading changes nothing and commits nothing. Before the first doStep every output
      follows the inputs it declares; in Initialization Mode it is that of the parameters
      as set at the time of reading (the state is built again from them). So a Gauss-Seidel
      master that sets the inputs at t_k and reads gets the outputs of t_k at once, a
      Jacobi master that reads after the step gets them one step later, and a master that
      reads in the order of the declared dependencies gets the Gauss-Seidel values.
    - ``doStep(t, dt)`` must start at the FMU's time (within ``1e-7 h``; after
      ``SetFMUState``, the restored state's time). With k the number of samples
      taken so far and t_k the instant of the next one, it is one of:

      * a sample step, ``|dt - h| <= 1e-7 h`` (rounding of the importer's clock) from
        t_k (within ``1e-7 h``): evaluates sample k with the inputs present, commits the
        state; the FMU's time becomes t_{k+1};
      * a step of n sample periods, ``|dt - n h| <= n 1e-7 h`` (n >= 2, e.g. the output
        interval of ``fmpy.simulate_fmu``): samples k to k + n - 1 with the inputs held
        (zero-order hold); the outputs are those of sample k + n - 1;
      * a short step, ``dt < h - 1e-7 h`` of any size, that ends by the next sample instant
        (``t + dt <= t_{k+1} + 1e-7 h``) and, when setupExperiment gave a stop time T, by T
        (``t + dt <= T + 1e-7 h``): no sample is taken and nothing changes but the FMU's
        time, which becomes t + dt: reading after it returns what reading before it would
        have returned (the outputs of sample k hold up to t_{k+1}). Further short steps
        are allowed up to t_{k+1}; a sample step only while the FMU's time is still within
        ``1e-7 h`` of t_k.

      Any other step raises: a step longer than h that is no whole number of sample
      periods, a sample step from elsewhere than t_k, a short step that would pass t_{k+1}
      (the outputs would hold sample k beyond its period) or the stop time.

      Why a short step is accepted with or without a stop time: a run whose length is no
      whole number of sample periods ends with one, the host's last step clamped at its
      stop time, and a host need not pass that stop time to setupExperiment (OMSimulator
      does not: stopTimeDefined = false). Its clock of t += h ends a 2 s run at 1 ms with a
      step of 1.09e-13 s. The block cannot know whether a short step is the last one, and
      need not: a short step takes no sample, and as it must end by t_{k+1}, no output is
      ever held beyond its sample period. A remainder within rounding of t_k does not even
      end the sampling: the next sample step is still allowed.
    - Event Mode (FMI 3.0, :meth:`update_discrete_states`): every sample instant t_k is a
      time event. An importer that enters Event Mode there, sets the inputs, reads and calls
      ``fmi3UpdateDiscreteStates`` gets sample k evaluated from the inputs present and
      committed at that call; the FMU's time stays t_k, and the next ``doStep(t_k, n h)``
      takes the samples k + 1 to k + n - 1 (none for n = 1) with the inputs held, or, shorter
      than h, ends by t_{k+1}. An importer that never enters Event Mode gets each sample taken
      by the step from its instant, as above; both give the same numbers. After the sample of
      t_k is taken, setting an input moves the outputs to the next sample, as after a step.
      :meth:`event_due` says whether the FMU's time is a sample instant whose sample is still
      to be taken (what ``fmi3DoStep`` reports as ``eventHandlingNeeded``).
    - Inputs must be finite: reading an output that depends on a non-finite input raises,
      and so does a step with any non-finite input. An output that would be
      non-finite raises.

    Subclasses add the variables, call :meth:`reset` at the end of their constructor and
    implement :meth:`build`, :meth:`outputs` and :meth:`commit`.
    """

    HAS_EVENTS = True
    #: the block in messages: "differs from the controller's sample_period"
    OWNER = "block"
    STATE = (*Block.STATE, "h", "t0", "samples", "live", "dirty", "pending", "last")

    def __init__(self, slave: Slave, description: str | None = None) -> None:
        super().__init__(slave, description)
        self.h = 1e-3
        self.samples = 0  # committed samples: the next is sample k = samples, at t0 + k h
        self.t0 = 0.0
        self.live: frozenset[int] = frozenset()  # outputs that moved to the next sample
        self.dirty = True  # inputs of live outputs were set since the last evaluation
        self.pending = True  # the law has not been evaluated with the inputs present
        self.last: Sequence[float] = []  # the outputs of the last evaluation

    def add_sample_period(self, description: str) -> None:
        """The Real parameter ``sample_period`` h, s (default 1 ms)."""
        self.add_parameter("sample_period", 1e-3, description, "s")

    def build(self) -> None:
        """(Re)create the state from the parameters as set; raise if one is not allowed."""
        raise NotImplementedError

    def outputs(self) -> Sequence[float]:
        """The outputs of the current sample, from the committed state and ``x``; changes no state."""
        raise NotImplementedError

    def commit(self) -> None:
        """Advance the state by one sample, with the inputs of the last evaluation."""
        raise NotImplementedError

    def reset(self) -> None:
        """Build the state from the parameters as set; the next sample is the first."""
        self.build()
        self.h = float(self.parameters["sample_period"])
        self.samples = 0
        self.live = frozenset(range(len(self.y)))
        self.dirty = self.pending = True

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        super().setup_experiment(start_time, stop_time)
        self.t0 = self.t

    def tolerance(self, step_size: float) -> float:
        return TOLERANCE * self.h

    def inputs_set(self, affected: frozenset[int]) -> None:
        self.pending = True
        if affected:
            live = self.live
            if not live:
                self.live = affected
            elif live is not affected and not affected <= live:
                self.live = live | affected
            self.dirty = True

    def refresh(self, idx: Sequence[int]) -> None:
        if not self.initialized:  # Initialization Mode: the outputs of the parameters as set now
            with contextlib.suppress(Exception):  # a value not allowed is reported by exitInitializationMode
                self.reset()
        if not self.dirty:
            return
        x, live = self.x, self.live
        if not all_finite(x):
            bad = {i for i, v in enumerate(x) if not _isfinite(v)}
            for j in idx:
                if j in live and self.feeds[j] & bad:
                    names = ", ".join(f"{self.input_names[i]} = {x[i]!r}" for i in sorted(self.feeds[j] & bad))
                    raise ValueError(f"input {names} is not allowed: inputs must be finite "
                                     f"(output {self.output_names[j]} depends on it)")
            live = frozenset(j for j in live if not self.feeds[j] & bad)  # the others stay dirty
        else:
            self.dirty = False
        new = self.outputs()
        self.pending = False
        self.last = new
        if not all_finite(new):
            self.dirty = True  # the non-finite ones raise whenever they are read
            for j in idx:
                if j in live and not _isfinite(new[j]):
                    self.check_outputs((j,), (new[j],))
            live = frozenset(j for j in live if _isfinite(new[j]))
        y = self.y
        if len(live) == len(y):
            y[:] = new
        else:
            for j in live:
                y[j] = new[j]

    def exit_initialization_mode(self) -> None:
        self.reset()
        self.initialized = True

    @property
    def taken(self) -> bool:
        """Whether the sample of the FMU's time was taken in Event Mode (the time has not moved since)."""
        return self.t0 + self.samples * self.h - self.t > TOLERANCE * self.h

    def event_due(self) -> bool:
        """Whether the FMU's time is a sample instant whose sample is still to be taken."""
        return abs(self.t - (self.t0 + self.samples * self.h)) <= TOLERANCE * self.h

    def update_discrete_states(self) -> float | None:
        """Event Mode: take the sample due at the FMU's time, if any (class docstring); the next sample instant.

        None when no sample instant lies ahead (after a step shorter than h that skipped one).
        """
        if self.event_due() and self.initialized:
            if self.error is not None:
                self.check_step(self.t, self.h)  # raises: no sample after a refused one
            try:
                evaluated = not (self.pending or self.dirty)
                if not evaluated:
                    require_finite(self.input_names, self.x)
                self._take(1, evaluated)
            except Exception as exc:
                raise self.refuse(exc) from None
            self._hold()
        t_next = self.t0 + self.samples * self.h
        return t_next if t_next > self.t - TOLERANCE * self.h else None

    @refusing
    def do_step(self, current_time: float, step_size: float) -> bool:
        evaluated = not (self.pending or self.dirty)  # then the inputs and outputs were found finite
        h = self.h
        t_k = self.t0 + self.samples * h
        if evaluated and current_time == self.t == t_k and step_size == h and self.error is None and self.initialized:
            self.commit()  # the step from the sample instant t_k, its sample evaluated (the common case)
            self.samples += 1
            return self._sampled()
        self.check_step(current_time, step_size)
        taken = self.taken  # the sample of current_time was taken in Event Mode: the next one is at t_k
        if not evaluated:
            require_finite(self.input_names, self.x)
        tol = TOLERANCE * h
        n = max(1, round(step_size / h))
        if abs(step_size - n * h) > tol * n:
            self._check_short_step(current_time, step_size, t_k - h if taken else t_k)
            self.t = current_time + step_size
            return True
        start = t_k - h if taken else t_k
        if abs(current_time - start) > tol:
            raise ValueError(
                f"a sample step must start at the sample instant t_k = {start!r} s, not at {current_time!r} s: "
                "after a step shorter than the sample period only further such steps up to the next sample "
                f"instant {start + h!r} s are allowed")
        if taken and n == 1:
            self.t = t_k  # the step after the sample taken in Event Mode only moves the time
            return True
        self._take(n - 1 if taken else n, evaluated)
        return self._sampled()

    def _take(self, n: int, evaluated: bool) -> None:
        """Commit the next n samples with the inputs present, held (checked finite by the caller).

        ``evaluated``: the first sample's outputs are ``last``, found finite.
        """
        for j in range(n):
            if j or not evaluated:
                if j or self.pending:
                    self.last = self.outputs()
                if not all_finite(self.last):
                    self.check_outputs(range(len(self.y)), self.last)
            self.commit()
            self.samples += 1

    def _check_short_step(self, current_time: float, step_size: float, t_k: float) -> None:
        """Raise unless the step off the sample grid is a short step that may end the run (class docstring)."""
        h, tol, end = self.h, TOLERANCE * self.h, current_time + step_size
        if step_size > h:
            raise ValueError(
                f"communication step {step_size!r} s differs from the {self.OWNER}'s sample_period {h!r} s: "
                f"expected a whole number of sample periods (within {TOLERANCE:g} relative) or a step shorter "
                "than one")
        if end > t_k + h + tol:
            raise ValueError(
                f"communication step {step_size!r} s from {current_time!r} s ends at {end!r} s, after the next "
                f"sample instant {t_k + h!r} s: a step shorter than the {self.OWNER}'s sample_period {h!r} s "
                "takes no sample and must end by the next sample instant")
        if self.stop is not None and end > self.stop + tol:
            raise ValueError(
                f"communication step {step_size!r} s from {current_time!r} s ends at {end!r} s, after the stop "
                f"time {self.stop!r} s of setupExperiment")

    def _hold(self) -> None:
        """After a sample: the outputs hold it until an input they declare is set."""
        self.y[:] = self.last
        self.live = _NONE
        self.dirty = False
        self.pending = True

    def _sampled(self) -> bool:
        """After the samples of a step: the outputs hold the last one, the FMU's time is the next t_k."""
        self._hold()
        self.t = self.t0 + self.samples * self.h
        return True

"""fishjax: a differentiable JAX simulator of soft robotic fish driven by muscle-like
active strain, coupled to incompressible flow (Hess, Tan & Gao 2020).

The public API is flat; each module holds one physical concept:

- :mod:`fishjax.grid`: the periodic half-staggered grid;
- :mod:`fishjax.fluid`: incompressible flow in a moving frame, FFT projection;
- :mod:`fishjax.diagnostics`: vorticity, energy, momentum, CFL;
- :mod:`fishjax.rollout`: chunked scans with blow-up detection;
- :mod:`fishjax.validation`: exact-solution and invariant checks.
"""

__version__ = "0.1.0"

from .grid import Grid as Grid
from .fluid import (FlowConfig as FlowConfig, FlowParams as FlowParams, FlowState as FlowState,
                    Fringe as Fringe, init_flow_state as init_flow_state,
                    make_flow_step as make_flow_step, project as project)
from .rollout import Status as Status, rollout as rollout, describe as describe

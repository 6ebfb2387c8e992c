"""fishjax: a differentiable JAX simulator of soft robotic fish driven by muscle-like
active strain, coupled to incompressible flow (Hess, Tan & Gao 2020).

The public API is flat; each module holds one physical concept:

- :mod:`fishjax.grid`: the periodic half-staggered grid;
- :mod:`fishjax.fluid`: incompressible flow in a moving frame, FFT projection;
- :mod:`fishjax.diagnostics`: vorticity, energy, momentum, CFL;
- :mod:`fishjax.beam`, :mod:`fishjax.material`, :mod:`fishjax.actuation`,
  :mod:`fishjax.solid`: the active-strain neo-Hookean body;
- :mod:`fishjax.kernels`, :mod:`fishjax.coupling`: the fictitious-domain / active-strain
  step, with its solid sub-problem in :mod:`fishjax.solid_update` (the block-tridiagonal
  solves in :mod:`fishjax.blocktri`); :mod:`fishjax.rigid`: bodies with prescribed motion;
- :mod:`fishjax.swim`: user-level swimming scenes; :mod:`fishjax.gait`: midline fit and
  turning figures; :mod:`fishjax.controller`: PID control;
- :mod:`fishjax.population`, :mod:`fishjax.optimize`, :mod:`fishjax.workers`,
  :mod:`fishjax.report`: batched closed-loop rollouts of PID genomes, U-NSGA-III with a
  resumable log, one worker process per CPU core, the seed's figures from a run;
- :mod:`fishjax.rollout`: chunked scans with blow-up detection;
- :mod:`fishjax.validation`: exact-solution and invariant checks.
"""

__version__ = "0.1.0"

from .grid import Grid as Grid
from .fluid import (FlowConfig as FlowConfig, FlowParams as FlowParams, FlowState as FlowState,
                    Fringe as Fringe, init_flow_state as init_flow_state,
                    make_flow_step as make_flow_step, project as project)
from .rollout import (Status as Status, rollout as rollout, describe as describe,
                      jit_rollout as jit_rollout)
from .beam import BeamGeometry as BeamGeometry, make_beam_mesh as make_beam_mesh
from .material import Material as Material
from .actuation import Actuation as Actuation
from .coupling import (SwimmerConfig as SwimmerConfig, SwimParams as SwimParams,
                       SwimState as SwimState, init_swim_state as init_swim_state,
                       make_swim_step as make_swim_step, observe as observe,
                       swim_check as swim_check)
from .solid_update import (Explicit as Explicit, Implicit as Implicit,
                           ImplicitCG as ImplicitCG)
from .swim import SwimSetup as SwimSetup, run_swim as run_swim
from . import gait as gait

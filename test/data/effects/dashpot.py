"""A user effect for the node and recorder tests: a dashpot parallel to the tissue."""

from tissue_sim_ros.core.identification.effect_api import Effect, EffectParameter
from tissue_sim_ros.core.mechanics.elements import Damper, Parallel

EFFECTS = [Effect(
    'node_dashpot', 'A dashpot parallel to the tissue', 'physics', 'signature', 'literature',
    'structural', parameters=(EffectParameter('bnode', 'N*s/m', 0.0, 1e4, 25.0),),
    transform=lambda e, form: Parallel(*e.children, Damper('bnode')))]

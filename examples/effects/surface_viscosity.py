"""A shear-thinning surface layer: an element law compiled into the stepper.

A film of mucus or interstitial fluid between tool and tissue resists the motion with a
force that grows less than linearly with speed (shear thinning): ``f = eta (|v| / v_ref)^n
sign(v)``, v_ref = 1 mm/s, in parallel with the tissue. The catalog's power-law dashpots sit
inside the Maxwell branches, where they relax; this one does not, so a hold shows no trace
of it and every ramp carries the same rate-dependent offset.

``tissue-sim effects --user --effects examples/effects/surface_viscosity.py`` checks it;
``--add surface_viscosity`` puts it in a model (docs/effects.md).
"""

from tissue_sim_ros.core.identification.effect_api import Effect, EffectParameter, ElementLaw

V_REF_M_PER_S = 1e-3  # eta is the force at 1 mm/s


def film_force(x_m, v_m_per_s, eta_film, n_film):
    """Return the film's force (N) at rate v (m/s): ``eta (|v|/v_ref)^n sign(v)``."""
    q = abs(v_m_per_s) / V_REF_M_PER_S
    f = eta_film * q ** n_film
    return f if v_m_per_s >= 0.0 else -f


EFFECTS = [
    Effect(
        'surface_viscosity',
        'Shear-thinning surface film (power-law viscous element)',
        'A fluid film between tool and tissue (mucus, interstitial fluid squeezed out at the'
        ' contact) resists motion with a stress that grows like a power n < 1 of the rate, and'
        ' does not relax: it acts while the tool moves and vanishes when it stops.',
        'An offset during every ramp, of one sign while pressing and the other while'
        ' retracting, that grows less than linearly with the ramp rate and is absent in holds.',
        'Bird, Armstrong, Hassager (1987) Dynamics of Polymeric Liquids, vol. 1 (power-law'
        ' fluids); Lai et al. (2010) Adv Drug Deliv Rev 61:86 (mucus rheology).',
        'element_law',
        parameters=(
            EffectParameter('eta_film', 'N', 0.0, 10.0, 0.01, 'film force at 1 mm/s'),
            EffectParameter('n_film', '-', 0.1, 1.0, 0.5,
                            'power of the rate: 1 a Newtonian film, lower thins more'),
        ),
        law=ElementLaw(film_force, depth_range_m=(0.0, 0.02), rate_range_m_per_s=0.1),
    ),
]

"""Example 1 — the Turn-in-Place body curve and its contact schedule at a few instants.

Prints, for Ā = 100 mm, the instantaneous amplitude A(τ), the wavelength λ(A) that keeps
the body 800 mm long, the contact-segment length ℓ_cont and how much of the body is down.
"""

import numpy as np

from gaits import tip
from gaits.wavelength import wavelength_mm

params = tip.TipParams(amplitude_mm=100.0)
sigma = np.linspace(-400.0, 400.0, 801)  # material points, 1 mm apart
for t in (0.0, 0.625, 1.25, 2.5, 3.75):
    curve = tip.body_curve(t, params, sigma)
    a = tip.amplitude_at(t, params)
    print(f"t = {t:5.3f} s  A = {a:6.2f} mm  λ = {wavelength_mm(a, 800.0):6.2f} mm  "
          f"ℓ_cont = {tip.contact_length_mm(t, params):5.1f} mm  "
          f"on the ground: {curve.contact.mean():4.0%}  "
          f"max lift {curve.xyz_mm[:, 2].max():4.1f} mm")

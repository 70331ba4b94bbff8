"""
Equal tuning: every law's default gains give the closed-loop bandwidth of Eq. 4.

The rule: on the nominal linear model m z_ddot = u (the drag and F_ext as
inputs), the tracking error of every law has the characteristic polynomial
(s + lambda)^n, n the law's order, i.e. all its poles at FL's -lambda
(Eq. 4: e'' + 2 lambda e' + lambda^2 e = 0). Bandwidth, not disturbance
stiffness: a law with an integrator (the PID, ArduSub's acceleration loop)
has an infinite static stiffness, so stiffness cannot be equalized across
laws with and without one, and the binomial polynomial is the critically
damped form Eq. 4 already has. The estimators are not laws: every FL variant
keeps Eq. 4's poles; what an estimator's own speed buys (the observer's
cut-off, INDI's one sample) is a gain sweep's question.

* sliding mode (core/law.py): its surface sigma = e_dot + lambda e puts
  the reduced-order pole at -lambda; its boundary layer is its own design,
  not this rule's: with phi = K/(m lambda) (Slotine's balance condition)
  the law inside the layer would be Eq. 4 with the drag model, FL-drag
  under another name, so phi is thinner (``smc_boundary``) and the layer's
  pole -K/(m phi) faster than -lambda: the switching gain K sets how hard
  the law pushes back onto the surface;
* PID: m e''' + K_D e'' + K_P e' + K_I e = 0, pid_bandwidth = lambda;
* ArduSub's cascade at equal tuning (``ardusub_equal``, core/ardusub.py),
  position P kp, velocity P kv, acceleration PI
  (kpa, kia; D = 0): (1 + kpa) s^3 + (kia + kpa kv) s^2 + kv (kpa kp + kia) s
  + kia kv kp. With kpa = 0 (the acceleration loop a pure integrator, which
  also keeps the accelerometer's noise out of u) it is s^3 + kia s^2 +
  kia kv s + kia kv kp = (s + lambda)^3: kia = 3 lambda, kv = lambda,
  kp = lambda / 3. The pilot's limits are ArduSub's own (they shape large
  moves only). ``ardusub`` flies ArduSub's own gains, not this rule's.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping


def equal_tuning(values: Mapping[str, Any]) -> Dict[str, float]:
    """
    Return the baselines' gains that put their poles at -lambda for ``values``' m and lambda.

    Keys are scenario parameters (``pid_bandwidth``,
    ``psc_posz_p``, ``psc_velz_p``, ``psc_accz_p``, ``psc_accz_i``,
    ``psc_accz_d``); config/default.yaml holds them for its m and lambda, and
    a sweep of lambda applies them for each lambda.
    """
    lam = float(values['lambda'])
    return {
        'pid_bandwidth': lam,
        'psc_posz_p': lam / 3.0,
        'psc_velz_p': lam,
        'psc_accz_p': 0.0,
        'psc_accz_i': 3.0 * lam,
        'psc_accz_d': 0.0,
    }

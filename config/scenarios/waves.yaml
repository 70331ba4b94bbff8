# Swell near the surface: at a few metres of depth the pressure field of an
# 8 s swell heaves a vehicle of this size with a force of some newtons; we take
# 10 N of amplitude (the paper's drag force peaks at about 6 N over the
# trajectory, so the waves dominate d): F_ext = 10 sin(2 pi t / 8) N.
/**:
  ros__parameters:
    wave_force_amplitude: 10.0
    wave_period: 8.0

"""The estimation maths, pure numpy/scipy (no zenoh, no rerun, no threads): the GP and its
kernels, the AP posterior, HGP, relative localization (Eq. 11), channel calibration, sample
thinning and cooperative map alignment."""

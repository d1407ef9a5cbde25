"""Offline post-processing of trial bags (thesis 3.6) and validation of the models against experiments (5.4).

* :mod:`.trial`      -- load a trial bag (contract topics + metadata), calibrate the inclinometer
* :mod:`.sections`   -- usable sections of alpha (3.6 step 3: period 0.3-1.0 s, amplitude >= 20 deg, >= 4 steps)
* :mod:`.settling`   -- steps of each run, dropped at the ends until settled (3.6 steps 5/7)
* :mod:`.fourier`    -- moving-window partial Fourier series fit of alpha and its derivatives (3.6 step 8)
* :mod:`.selection`  -- the selection file (reproducible override of the automatic selection)
* :mod:`.process`    -- one trial end to end; :mod:`.tables` -- CSV/JSON outputs, Steps/Trial Stdv (5.4)
* :mod:`.figures`    -- selection figure, figures 3.5, 5.4, 5.5 (matplotlib, Agg)
* :mod:`.validation` -- both models at each trial's parameters, relative errors (5.4)
* :mod:`.cli`        -- ``walker-postprocess process|validate``
"""

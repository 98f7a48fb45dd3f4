"""
Fitting a model to a record
===========================

:func:`servovalve.identify.identify` fits any numeric parameter of any model to a measured
record of the bench, with 95 % intervals. The "record" here is an HF run of the paper's bench,
sampled at 1 kHz with noise; C5q's flow gain and the jack's viscous friction are fitted to it.
"""

import numpy as np

from servovalve.bench import simulate
from servovalve.identify import identify

record = simulate("HF").to_pandas()
record = record.iloc[:: max(1, len(record) // 1000)].reset_index(drop=True)   # about 1 kHz
rng = np.random.default_rng(0)
record["xj_m"] = record["xj_m"] + rng.normal(0.0, 5e-6, len(record))          # 5 um noise

fit = identify(record, model="C5q", free=["gains.gq", "jack.cj"], signals=["xj"])
print(fit.status)
for name, value in fit.values.items():
    lo, hi = fit.ci[name]
    print(f"{name} = {value:.4g}  (95 %: {lo:.4g} .. {hi:.4g})")

# %%
# The record, the model at its start values and the fitted model.

fit.plot("overlay")

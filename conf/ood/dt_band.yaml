# Two-sided dispersion thresholding: keep samples whose tr(Lambda) lies in the central band of the
# training set's, between its (1-q)/2 and (1+q)/2 quantiles (too certain samples are rejected as well
# as too uncertain ones). Needs rep=A. The score is the two-sided quantile level |2F(tr Lambda) - 1|
# (rotlearn/ood/methods.py DispersionBand), so the usual q-quantile threshold keeps that band.
# Options and defaults: rotlearn/config_schema.py DtBandOptions.
defaults:
  - /schema/ood/dt_band@_here_
  - _self_

# Everything on: scalars, histograms, value/policy surfaces, a final evaluation video.
defaults:
  - /schema/logger/logger@_here_

# Tabular Q on a finite env's state index.
defaults:
  - /schema/approximator/one_hot@_here_

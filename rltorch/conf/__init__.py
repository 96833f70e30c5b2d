"""The Hydra configs of rltorch-train (a package so that Hydra finds them as ``pkg://rltorch.conf``)."""

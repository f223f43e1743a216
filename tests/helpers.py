"""Shared test helpers: composing the packaged Hydra config."""

from hydra import compose, initialize_config_module

from lpjax import config as config_lib


def compose_config(*overrides: str):
    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=list(overrides))
    config_lib.validate(cfg)
    return cfg

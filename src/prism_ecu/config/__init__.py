"""Configuration model, validation and loading (TOML)."""

from prism_ecu.config.model import Config, ConfigError, load_config, parse_config

__all__ = ["Config", "ConfigError", "load_config", "parse_config"]

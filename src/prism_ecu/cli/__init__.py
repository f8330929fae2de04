"""The ``prism-ecu`` command: one module per subcommand, thin wrappers over the layers below."""

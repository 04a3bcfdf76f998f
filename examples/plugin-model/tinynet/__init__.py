"""An example dogma-bench plugin: ``tinynet.model.TinyNet``, registered as ``tinynet``."""

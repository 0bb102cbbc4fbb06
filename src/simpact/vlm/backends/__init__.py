"""Built-in VLM backends. Each module is loaded through the ``simpact.vlm_backends`` entry-point group."""

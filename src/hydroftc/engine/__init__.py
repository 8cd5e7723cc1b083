"""The engine: flat-array physics (`physics`), its layouts (`layout`) and the generator of
specialised straight-line modules per arm structure (`codegen`)."""

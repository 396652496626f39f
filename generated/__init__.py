"""Generated steering artifacts of the bundled models (data; written by `kinorrt codegen`)."""

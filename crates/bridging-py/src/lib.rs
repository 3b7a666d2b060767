//! Placeholder: the Python bindings (issue 5) are being built here.

//! EXR and PNG input/output, channel presets.

"""The scenario simulator behind ``mhri-replay record synth`` (see config.py for its knobs)."""

"""Files out: PNG sequences, MP4 and GIF (and, with the svBRDF variant, EXR map sequences). No learning."""

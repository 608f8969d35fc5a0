"""The browser viewer (``ndae view``): a self-contained static folder (index.html, view.js, view.json and the
frames) that scrubs time, moves the flash and tiles the maps in WebGL2, evaluating renderer/'s flash model.

- ``build``: writes the folder from an export folder's EXR maps (svBRDF) or from sampled frames (RGB).
- ``serve``: serves a folder on 127.0.0.1 until Ctrl-C.
- ``static/``: the page and its module, copied as they are.
"""

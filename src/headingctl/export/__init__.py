"""The controller on the vehicle: C code generated from its law, and the loop it runs in.

- :func:`export_controller` (``headingctl export``) writes a
  :class:`~headingctl.control.streaming.StreamingController` as a C99 header and
  source (:mod:`.cgen`, from the templates of :mod:`.templates`), a README with the
  wiring and the footprint, and test vectors made by the Python reference
  (:mod:`.vectors`), each vector with the tolerance of the exported precision
  (:mod:`.bound`);
- :func:`~.compiled.load` compiles the generated code and calls it from Python;
- :func:`~.inloop.run_in_loop` runs either controller in the simulated loop, one
  sample at a time.
"""

from .files import PRECISIONS, ExportResult, export_controller, file_names

__all__ = ["PRECISIONS", "ExportResult", "export_controller", "file_names"]

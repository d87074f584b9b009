"""The ``surfid fit`` pipeline: from a probing log to identified surfaces and outputs.

One module per stage, each loading what the stage needs, calling the library
and noting what it did; the stage order is written once, in
:mod:`surfid.pipeline.run` (:func:`run_fit`, :func:`identify`,
:func:`analyse_logs`):

1. read (:mod:`~surfid.pipeline.read`): any lab log (:func:`surfid.io.read_log`,
   format detected) or a session file, one :class:`~surfid.io.records.ProbeLog`
   per run;
2. wrench (:mod:`~surfid.pipeline.wrench`): the run's poses, once
   (:class:`surfid.robot.poses.RunPoses`), then gravity compensation, the
   zero-phase low-pass, the free-air samples and the sensor-bias drift
   (:func:`surfid.wrench.record.run_wrench`, a
   :class:`~surfid.wrench.record.RunWrench`);
3. segment and 4. geometry (:mod:`~surfid.pipeline.contact`): contacts by
   hysteresis on the normal force (:func:`surfid.contact.segment_contacts`),
   contact points, outward normals and weights
   (:func:`surfid.contact.contact_geometry`, a
   :class:`~surfid.contact.points.ContactPoints`);
5. fit (:mod:`~surfid.pipeline.fit`): sequential extraction of planes,
   cylinders and spheres with model selection (:func:`surfid.fit.extract_surfaces`)
   and the probing corrections; the report's sections and the comparison
   with the nominal placement (:mod:`surfid.report.assemble`);
6. outputs (:mod:`~surfid.pipeline.outputs`): ``report.json``,
   ``report.html``, ``surfaces.glb/.ply/.stl``, ``contacts.ply`` (+
   ``contacts_mesh.ply``), ``scene.mcap``, ``cell.toml``, ``cell.mod`` and
   ``cell_tf.yaml``.

Every repair, skip and doubt of every step (the logs' notes and the
pipeline's own) ends up in the report's ``warnings``. Outputs are written
into a temporary folder beside OUTDIR and moved into place at the very end,
so a failure leaves nothing half-written in OUTDIR. See ``docs/fit.md``.
"""

from __future__ import annotations

from surfid.fit.probing import autocorrelation_time
from surfid.pipeline.contact import BIAS_EXTRAPOLATION_WARN
from surfid.pipeline.fit import _recheck_normals
from surfid.pipeline.notes import Collector, FitReport
from surfid.pipeline.options import OUTPUT_FILES, STEPS, FitOptions, Progress
from surfid.pipeline.outputs import make_tmpdir as _make_tmpdir
from surfid.pipeline.outputs import move_into_place as _move_into_place
from surfid.pipeline.outputs import prepare_outdir as _prepare_outdir
from surfid.pipeline.outputs import write_outputs as _write_outputs
from surfid.pipeline.run import analyse_logs, identify, run_fit

_Collector = Collector
"""The name the collector had (tests and callers pass one to :func:`analyse_logs`)."""

__all__ = [
    "BIAS_EXTRAPOLATION_WARN",
    "OUTPUT_FILES",
    "STEPS",
    "FitOptions",
    "FitReport",
    "Progress",
    "analyse_logs",
    "autocorrelation_time",
    "identify",
    "run_fit",
]

_ = (_make_tmpdir, _move_into_place, _prepare_outdir, _recheck_normals,
     _write_outputs)  # the private names of the one-module pipeline

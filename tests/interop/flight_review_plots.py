"""Runs PX4 Flight Review's own plotting code on a ULog, headless, and
reports what it draws (issue S).

    python flight_review_plots.py FLIGHT_REVIEW_APP_DIR LOG.ulg

FLIGHT_REVIEW_APP_DIR is Flight Review's `app/` (a copy lives in the
steering repository's shared/reference/flight_review/app). Prints one JSON
object: the plot page's figures (title, whether any renderer has a finite
value beside its time axis), the PID-analysis page's, and any exception
with its traceback; exits 1 on
an exception, 0 otherwise. Flight Review runs inside a Bokeh server
document; here a plain Document stands in, with the request headers the
code reads.
"""

import json
import os
import sys
import tempfile
import traceback


def figures_of(obj, out):
    """Every Bokeh figure under obj (layouts, tabs, lists)."""
    from bokeh.models import Plot

    if isinstance(obj, (list, tuple)):
        for o in obj:
            figures_of(o, out)
        return out
    if isinstance(obj, Plot):
        out.append(obj)
        return out
    for attr in ("children", "tabs", "child"):
        sub = getattr(obj, attr, None)
        if sub is None:
            continue
        if attr == "children" and isinstance(sub, list):
            for c in sub:
                figures_of(c[0] if isinstance(c, tuple) else c, out)
        elif attr == "tabs":
            for t in sub:
                figures_of(getattr(t, "child", t), out)
        else:
            figures_of(sub, out)
    return out


def has_data(fig):
    """Whether any glyph renderer of fig has a data column (other than the
    time axis) with at least one finite number: a figure whose only series
    are NaN (fields the log marks unknown) draws nothing."""
    import numpy as np

    def finite(v):
        if isinstance(v, (str, bytes)):
            return False  # labels and colours are not data
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            # ragged columns (images, patches): look inside each element
            try:
                return any(finite(e) for e in v)
            except TypeError:
                return False
        return bool(np.isfinite(a).any())

    for r in fig.renderers:
        src = getattr(r, "data_source", None)
        data = getattr(src, "data", None) or {}
        for k, v in data.items():
            if k == "timestamp":
                continue
            if finite(v):
                return True
    return False


def title_of(fig):
    t = getattr(fig, "title", None)
    return getattr(t, "text", None) or str(t or "")


def describe(plots):
    figs = figures_of(plots, [])
    return [{"title": title_of(f), "data": has_data(f)} for f in figs]


def main():
    # Flight Review prints as it goes: keep standard output for the report.
    report = sys.stdout
    sys.stdout = sys.stderr
    app, log = sys.argv[1], sys.argv[2]
    plot_app = os.path.join(app, "plot_app")
    if not os.path.isdir(plot_app):
        report.write(json.dumps({"exception": "no plot_app in " + app}) + "\n")
        return 1
    # Flight Review reads its settings relative to plot_app; keep its
    # working files out of the copy (read-only in CI).
    work = tempfile.mkdtemp(prefix="flight-review-")
    os.environ.setdefault("HOME", work)
    sys.path.insert(0, plot_app)
    os.chdir(work)

    from bokeh.document import Document
    import bokeh.io

    class Request:
        headers = {"User-Agent": "hil-gateway-tests"}
        arguments = {}

    class Session:
        request = Request()

    class ServerDocument(Document):
        """A Bokeh document as the server hands it to Flight Review."""

        @property
        def session_context(self):
            return Session()

    doc = ServerDocument()
    bokeh.io.curdoc = lambda: doc
    import bokeh.plotting

    bokeh.plotting.curdoc = lambda: doc

    result = {"log": log}
    try:
        import configured_plots
        import pid_analysis_plots
        from helper import load_ulog_file
        from db_entry import DBData
        from pyulog.px4 import PX4ULog

        configured_plots.curdoc = lambda: doc
        ulog = load_ulog_file(log)
        px4_ulog = PX4ULog(ulog)
        px4_ulog.add_roll_pitch_yaw()
        result["mav_type"] = px4_ulog.get_mav_type()
        plots = configured_plots.generate_plots(
            ulog, px4_ulog, DBData(), None, "3d?log=x", "?plots=pid_analysis&log=x"
        )
        result["plots"] = describe(plots)
        result["title_html"] = doc.template_variables.get("title_html", "")
        pid = pid_analysis_plots.get_pid_analysis_plots(ulog, px4_ulog, DBData(), "?log=x")
        result["pid_analysis"] = describe(pid)
    except Exception as e:  # the test wants the traceback, whatever it is
        result["exception"] = "{}: {}".format(type(e).__name__, e)
        result["traceback"] = traceback.format_exc()
        report.write(json.dumps(result) + "\n")
        return 1
    report.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

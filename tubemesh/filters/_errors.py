"""Filters fail the VTK way, with the CLI's words: Update() returns 0, the outputs are emptied,
and an ErrorEvent carries the same one line the CLI prints after "error: "."""
from __future__ import annotations

import functools

from vtkmodules.vtkCommonCore import vtkCommand, vtkOutputWindow
from vtkmodules.vtkCommonDataModel import vtkDataObject

from ..safety import one_line


def fails_cleanly(request_data):
    """Decorate RequestData: any exception empties every output port, reports one_line(exc)
    (ErrorEvent with the text as call data if someone observes it, else VTK's output window)
    and returns 0, so the pipeline stops instead of passing on a stale or partial result. Each
    run starts with no warnings and no messages (report_warning, report_message): they are this
    run's, not the sum of every run of the filter."""
    @functools.wraps(request_data)
    def wrapper(self, request, inInfo, outInfo):
        self.warnings, self.messages = [], []
        try:
            return request_data(self, request, inInfo, outInfo)
        except Exception as exc:      # noqa: BLE001 - a filter must not raise into VTK's C++ pipeline
            for port in range(self.GetNumberOfOutputPorts()):
                out = outInfo.GetInformationObject(port).Get(vtkDataObject.DATA_OBJECT())
                if out is not None:
                    out.Initialize()
            report_error(self, one_line(exc))
            return 0
    return wrapper


def report_error(algorithm, message: str):
    """VTK's vtkErrorMacro for Python algorithms: ErrorEvent if observed, else the output window."""
    algorithm.last_error = message
    if algorithm.HasObserver(vtkCommand.ErrorEvent):
        algorithm.InvokeEvent(vtkCommand.ErrorEvent, message)
    else:
        vtkOutputWindow.GetInstance().DisplayErrorText(f"{type(algorithm).__name__}: {message}\n")


def report_warning(algorithm, message: str):
    """vtkWarningMacro for Python algorithms: WarningEvent if observed, else the output window.
    The run's are kept in algorithm.warnings (a doubtful result is never silent)."""
    algorithm.warnings = [*getattr(algorithm, "warnings", []), message]
    if algorithm.HasObserver(vtkCommand.WarningEvent):
        algorithm.InvokeEvent(vtkCommand.WarningEvent, message)
    else:
        vtkOutputWindow.GetInstance().DisplayWarningText(f"{type(algorithm).__name__}: {message}\n")


def report_message(algorithm, message: str):
    """Progress text of a long run (a rebuild after a mesh refusal): VTK's output window as text,
    ParaView's Output Messages, never a warning; the run's are kept in algorithm.messages."""
    algorithm.messages = [*getattr(algorithm, "messages", []), message]
    vtkOutputWindow.GetInstance().DisplayText(f"{type(algorithm).__name__}: {message}\n")

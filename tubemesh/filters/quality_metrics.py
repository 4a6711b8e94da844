"""QualityMetrics: per-element quality of hexahedral / Lagrange-hexahedral grids.

vtkMeshQuality gives NaN for Lagrange hexes; this filter evaluates the curved map itself
(:mod:`tubemesh.quality`; definitions there). At p = 1 ScaledJacobian equals vtkMeshQuality's
HexScaledJacobian.

Input (port 0): vtkUnstructuredGrid of VTK_HEXAHEDRON, VTK_TRIQUADRATIC_HEXAHEDRON or
VTK_LAGRANGE_HEXAHEDRON cells of one order.

Output port 0: the input grid (shallow copy) plus cell arrays
  ScaledJacobian (float64), MinDetJ (float64, smallest det J sampled on [0,1]^3, length^3),
  JacobianRatio (float64, Bernstein lower bound of det J / |det J(centre)|; < 0 where inverted),
  Validity (int8, the certificate of tubemesh.validity: 1 certified valid, 0 certified invalid,
  -1 uncertain), Valid (uint8, 1 where certified valid), EquiangularSkewness (float64, paper
  eq. 14); field data <Array>Statistics (1 tuple, 4 components min, p5, median, max) for each of
  the four float arrays, CertifiedValid, CertifiedInvalid, UncertainElements and
  InvalidElements (int64, not certified valid = invalid + uncertain), ElementOrder (int64) and
  WallSelfIntersections (int64, pairs of boundary faces whose curved surfaces cross,
  tubemesh.intersections).
Output port 1: vtkTable histogram, NumberOfBins rows; for each metric M of the four float
  arrays the columns M_BinLower, M_BinUpper, M_BinCenter (float64) and M_Count (int64). In
  ParaView: Bar Chart View, X array M_BinCenter, series M_Count (the paper's Figs. 22-23).

Usage with plain VTK::

    f = QualityMetrics(); f.SetInputData(grid); f.Update()
    grid_q, table = f.GetOutputDataObject(0), f.GetOutputDataObject(1)
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonCore import vtkDoubleArray
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkTable, vtkUnstructuredGrid

from ..intersections import self_intersections
from ..quality import element_quality, histogram, quality_report, summarize
from ..vtkio.arrays import points_of, to_vtk_array
from ..vtkio.hexmesh import grid_hex_cells
from ._errors import fails_cleanly

#: VTK array name -> tubemesh.quality attribute (the histogrammed, summarised metrics).
ARRAYS = {"ScaledJacobian": "scaled_jacobian", "MinDetJ": "min_det_j", "JacobianRatio": "jacobian_ratio",
          "EquiangularSkewness": "skewness"}
VALID, VALIDITY = "Valid", "Validity"


class QualityMetrics(VTKPythonAlgorithmBase):
    """Hex / Lagrange-hex grid -> same grid with quality cell arrays (0) + histogram table (1).

    Properties:
      NumberOfBins (int, default 20, >= 1): histogram bins per metric, over the data range of
        that metric (finite values only).
    """

    def __init__(self):
        VTKPythonAlgorithmBase.__init__(self, nInputPorts=1, inputType="vtkUnstructuredGrid", nOutputPorts=2)
        self._bins = 20
        self.quality = None  #: last tubemesh.quality.ElementQuality
        self.report = None   #: last quality_report dict

    def SetInputData(self, data):
        """Convenience for plain VTK: same as SetInputDataObject(0, data)."""
        self.SetInputDataObject(0, data)

    def SetNumberOfBins(self, n):
        n = int(n)
        if n < 1:
            raise ValueError(f"NumberOfBins must be >= 1, got {n}")
        if n != self._bins:
            self._bins = n
            self.Modified()

    def GetNumberOfBins(self):
        return self._bins

    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkTable" if port == 1 else "vtkUnstructuredGrid")
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        grid = vtkUnstructuredGrid.GetData(inInfo[0], 0)
        cells, p = grid_hex_cells(grid)
        q = element_quality(points_of(grid), cells, p)
        self.quality, self.report = q, quality_report(q)

        out = vtkUnstructuredGrid.GetData(outInfo, 0)
        out.ShallowCopy(grid)
        cd, fd = out.GetCellData(), out.GetFieldData()
        for name, attr in ARRAYS.items():
            values = getattr(q, attr)
            cd.AddArray(to_vtk_array(values, name))
            s = summarize(values)
            stats = vtkDoubleArray()
            stats.SetName(f"{name}Statistics")
            stats.SetNumberOfComponents(4)
            for c, label in enumerate(("min", "p5", "median", "max")):
                stats.SetComponentName(c, label)
            stats.InsertNextTuple([s["min"], s["p5"], s["median"], s["max"]])
            fd.AddArray(stats)
        cd.AddArray(to_vtk_array(q.validity.astype(np.int8), VALIDITY))
        cd.AddArray(to_vtk_array(q.valid.astype(np.uint8), VALID))
        for name, count in (("CertifiedValid", int(q.valid.sum())), ("CertifiedInvalid", q.n_certified_invalid),
                            ("UncertainElements", q.n_uncertain), ("InvalidElements", q.n_invalid)):
            fd.AddArray(to_vtk_array(np.array([count], np.int64), name))
        fd.AddArray(to_vtk_array(np.array([p], np.int64), "ElementOrder"))
        self.crossings = self_intersections(SimpleNamespace(points=points_of(grid), cells=cells, order=p,
                                                            cell_data={}))
        fd.AddArray(to_vtk_array(np.array([self.crossings.count], np.int64), "WallSelfIntersections"))

        table = vtkTable.GetData(outInfo, 1)
        for name, attr in ARRAYS.items():
            edges, centres, counts = histogram(getattr(q, attr), bins=self._bins)
            for suffix, col in (("BinLower", edges[:-1]), ("BinUpper", edges[1:]), ("BinCenter", centres),
                                ("Count", counts)):
                table.AddColumn(to_vtk_array(col, f"{name}_{suffix}"))
        return 1

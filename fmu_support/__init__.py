"""What every FMU of cable-cosim shares: parameter specs, the slaves' helper objects, the FMI library.

The build copies these modules flat into every FMU, next to the FMU's own package.

- :mod:`fmu_support.paramspec`: parameter sets as frozen dataclasses with names, units
  and allowed ranges (FMI-free: the math packages and the master use it);
- :mod:`fmu_support.compiled`: the compiled form of a package's kernels, where it fits
  (FMI-free);
- :mod:`fmu_support.block`: :class:`~fmu_support.block.Block`, the helper object of one
  slave (its variables, their fast access, the checks, the FMU state), for either FMI version;
- :mod:`fmu_support.sampled` and :mod:`fmu_support.continuous`: the two exchange rules,
  :class:`~fmu_support.sampled.SampledBlock` (control laws, TDE buffer) and
  :class:`~fmu_support.continuous.ContinuousBlock` (plant, reference);
- :mod:`fmu_support.grid`: the communication grid recovered from an importer's clock;
- :mod:`fmu_support.fmu_state`: the FMU state as plain data and its serialized form;
- :mod:`fmu_support.slave` and :mod:`fmu_support.slave3`: :class:`~fmu_support.slave.BlockMethods`
  and :class:`~fmu_support.slave3.BlockMethods3`, the FMI 2.0 and FMI 3.0 methods of an FMU
  class, each handed to its block, and the variable classes of PythonFMU and PythonFMU3
  (the only modules that import them);
- ``native/``: the project's FMI 2.0 and 3.0 library in C, which runs the slaves (see its README).

A block module (``plant_block.py``, ``law_block.py``, ...) subclasses one of the two exchange
rules with the variables and the model; an FMU script defines one class that derives from
``BlockMethods`` and ``Fmi2Slave`` (``*_fmu.py``) or from ``BlockMethods3`` and ``Fmi3Slave``
(``*_fmu3.py``) and creates the block::

    class Pid(BlockMethods, Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.block = LawBlock(self, PidLaw)

That class must define its own ``__init__`` in the script. PythonFMU's stock FMI library
(which an FMU built without a C compiler carries) runs the script again at every
instantiation and keeps the module alive only through the functions defined in the
script's classes, so a class that defines none fails to instantiate a second time.
"""

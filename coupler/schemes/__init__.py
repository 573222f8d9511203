"""The coupling engine: who advances when, with which interface data (docs/coupling.md).

* ``coupling.py``: :class:`~coupler.schemes.coupling.Coupling`, the windows of the serial-explicit,
  parallel-explicit and implicit schemes, the added-mass and oscillation checks;
* ``accelerators.py``: the updates of the implicit iterate (Aitken, IQN-ILS, constant relaxation);
* ``handles.py``: the participants as the schemes see them, in this process or behind the hub;
* ``records.py``: the record of one window (``/coupling/windows`` in results.h5);
* ``settings.py``: the ``[coupling]`` settings, the scheme choices and the errors that stop a run.
"""

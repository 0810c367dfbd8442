import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Vector2(_message.Message):
    __slots__ = ("x", "y")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ...) -> None: ...

class ActionSequence(_message.Message):
    __slots__ = ("timestamp", "id", "units", "deltas", "metric_waypoint_spacing")
    class Units(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        UNITS_UNSPECIFIED: _ClassVar[ActionSequence.Units]
        NORMALIZED: _ClassVar[ActionSequence.Units]
        WAYPOINT_UNITS: _ClassVar[ActionSequence.Units]
        METRES: _ClassVar[ActionSequence.Units]
    UNITS_UNSPECIFIED: ActionSequence.Units
    NORMALIZED: ActionSequence.Units
    WAYPOINT_UNITS: ActionSequence.Units
    METRES: ActionSequence.Units
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    ID_FIELD_NUMBER: _ClassVar[int]
    UNITS_FIELD_NUMBER: _ClassVar[int]
    DELTAS_FIELD_NUMBER: _ClassVar[int]
    METRIC_WAYPOINT_SPACING_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    id: str
    units: ActionSequence.Units
    deltas: _containers.RepeatedCompositeFieldContainer[Vector2]
    metric_waypoint_spacing: float
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., id: _Optional[str] = ..., units: _Optional[_Union[ActionSequence.Units, str]] = ..., deltas: _Optional[_Iterable[_Union[Vector2, _Mapping]]] = ..., metric_waypoint_spacing: _Optional[float] = ...) -> None: ...

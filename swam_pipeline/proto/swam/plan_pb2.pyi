import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from swam_pipeline.proto.swam import action_pb2 as _action_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TimePart(_message.Message):
    __slots__ = ("name", "seconds")
    NAME_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    name: str
    seconds: float
    def __init__(self, name: _Optional[str] = ..., seconds: _Optional[float] = ...) -> None: ...

class Plan(_message.Message):
    __slots__ = ("timestamp", "id", "source_stamp", "method", "seed", "actions", "waypoints_m", "waypoints_units", "planning_latency_s", "frames_dropped", "time_breakdown", "goal_stamp")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    ID_FIELD_NUMBER: _ClassVar[int]
    SOURCE_STAMP_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    WAYPOINTS_M_FIELD_NUMBER: _ClassVar[int]
    WAYPOINTS_UNITS_FIELD_NUMBER: _ClassVar[int]
    PLANNING_LATENCY_S_FIELD_NUMBER: _ClassVar[int]
    FRAMES_DROPPED_FIELD_NUMBER: _ClassVar[int]
    TIME_BREAKDOWN_FIELD_NUMBER: _ClassVar[int]
    GOAL_STAMP_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    id: str
    source_stamp: _timestamp_pb2.Timestamp
    method: str
    seed: int
    actions: _action_pb2.ActionSequence
    waypoints_m: _containers.RepeatedCompositeFieldContainer[_action_pb2.Vector2]
    waypoints_units: _containers.RepeatedCompositeFieldContainer[_action_pb2.Vector2]
    planning_latency_s: float
    frames_dropped: int
    time_breakdown: _containers.RepeatedCompositeFieldContainer[TimePart]
    goal_stamp: _timestamp_pb2.Timestamp
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., id: _Optional[str] = ..., source_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., method: _Optional[str] = ..., seed: _Optional[int] = ..., actions: _Optional[_Union[_action_pb2.ActionSequence, _Mapping]] = ..., waypoints_m: _Optional[_Iterable[_Union[_action_pb2.Vector2, _Mapping]]] = ..., waypoints_units: _Optional[_Iterable[_Union[_action_pb2.Vector2, _Mapping]]] = ..., planning_latency_s: _Optional[float] = ..., frames_dropped: _Optional[int] = ..., time_breakdown: _Optional[_Iterable[_Union[TimePart, _Mapping]]] = ..., goal_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ...) -> None: ...

import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TrainingStep(_message.Message):
    __slots__ = ("timestamp", "step", "loss", "loss_rgb", "loss_depth", "loss_actions", "loss_vgar", "loss_tsr", "learning_rate", "samples_per_second", "grad_norm", "loss_condition")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    LOSS_FIELD_NUMBER: _ClassVar[int]
    LOSS_RGB_FIELD_NUMBER: _ClassVar[int]
    LOSS_DEPTH_FIELD_NUMBER: _ClassVar[int]
    LOSS_ACTIONS_FIELD_NUMBER: _ClassVar[int]
    LOSS_VGAR_FIELD_NUMBER: _ClassVar[int]
    LOSS_TSR_FIELD_NUMBER: _ClassVar[int]
    LEARNING_RATE_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_PER_SECOND_FIELD_NUMBER: _ClassVar[int]
    GRAD_NORM_FIELD_NUMBER: _ClassVar[int]
    LOSS_CONDITION_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    step: int
    loss: float
    loss_rgb: float
    loss_depth: float
    loss_actions: float
    loss_vgar: float
    loss_tsr: float
    learning_rate: float
    samples_per_second: float
    grad_norm: float
    loss_condition: float
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., step: _Optional[int] = ..., loss: _Optional[float] = ..., loss_rgb: _Optional[float] = ..., loss_depth: _Optional[float] = ..., loss_actions: _Optional[float] = ..., loss_vgar: _Optional[float] = ..., loss_tsr: _Optional[float] = ..., learning_rate: _Optional[float] = ..., samples_per_second: _Optional[float] = ..., grad_norm: _Optional[float] = ..., loss_condition: _Optional[float] = ...) -> None: ...

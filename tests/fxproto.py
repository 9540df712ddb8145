"""Decode Foxglove protobuf messages with the schema a file or a server carries.

The schema data is a serialized ``google.protobuf.FileDescriptorSet`` (what Foxglove's
schemas are); the message classes are built from it by Google's ``protobuf`` package, so
a message that does not match the schema it was sent with fails here, whoever encoded it.
"""
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from google.protobuf.unknown_fields import UnknownFieldSet


def decoder(name: str, schema_data: bytes):
    """A function bytes -> dict (field names as in the schema, defaults included)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))

    def decode(data: bytes) -> dict:
        msg = cls.FromString(data)
        assert len(UnknownFieldSet(msg)) == 0, f"{name}: fields the schema does not have"
        return json_format.MessageToDict(msg, preserving_proto_field_name=True,
                                         always_print_fields_with_no_presence=True)
    return decode


def official_schema(name: str) -> bytes:
    """The schema foxglove-sdk ships for ``foxglove.<Type>``."""
    from foxglove import messages
    return getattr(messages, name.split(".", 1)[1]).get_schema().data

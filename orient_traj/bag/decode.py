"""
Recorded orientations and twists decoded into plain numbers (rclpy is imported on use).

:func:`stamped_values` deserializes the ``geometry_msgs`` messages the node records, as a
bag reader gives them, into each message's header stamp and its values.
"""

ORIENTATION_TYPE = 'geometry_msgs/msg/QuaternionStamped'
TWIST_TYPE = 'geometry_msgs/msg/TwistStamped'


class Undecodable(Exception):
    """
    A recorded message does not deserialize as its type.

    Attributes
    ----------
    message : RecordedMessage
        The message, as the reader gave it (``topic``, ``type``, ``data``, ``log_time``).
    reason : str
        Why, in the words of rclpy's deserializer (its first clause).

    """

    def __init__(self, message, reason):
        super().__init__(reason)
        self.message = message
        self.reason = reason


def stamped_values(messages, twist_topic=None):
    """
    Deserialize recorded QuaternionStamped and TwistStamped messages one by one.

    Parameters
    ----------
    messages : iterable of RecordedMessage
        As :meth:`orient_traj.bag.reader.BagReader.messages` yields them.
    twist_topic : str, optional
        The topic of TwistStamped messages; every other message is a QuaternionStamped.

    Yields
    ------
    tuple of (RecordedMessage, int, tuple of float)
        The message, its header stamp in ns, and its values: the quaternion's x, y, z, w,
        or the twist's angular x, y, z (rad/s).

    Raises
    ------
    Undecodable
        A message whose bytes are not one of its type.

    """
    from geometry_msgs.msg import QuaternionStamped, TwistStamped
    from rclpy.serialization import deserialize_message

    for message in messages:
        is_twist = message.topic == twist_topic
        try:
            msg = deserialize_message(message.data,
                                      TwistStamped if is_twist else QuaternionStamped)
        except RuntimeError as err:
            raise Undecodable(message, str(err).split(',')[0]) from err
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if is_twist:
            angular = msg.twist.angular
            yield message, ns, (angular.x, angular.y, angular.z)
        else:
            q = msg.quaternion
            yield message, ns, (q.x, q.y, q.z, q.w)

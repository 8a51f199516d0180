"""Per-sample messages filled in place: the ``raw_sample`` of a rig's sample.

A node that publishes a message every period keeps one instance per topic and
fills it before each publish (realtime_tools' ``RealtimePublisher`` keeps its
``msg_`` so): building a message costs about as much as publishing it (a
``RawSample`` builds a Header, a Time and four numpy arrays). rclpy converts
the message during ``publish``, so the instance may be filled again as soon as
``publish`` returns; only one thread may fill and publish it.
"""


def fill_raw_sample(msg, sample, flags: int = 0):
    """Fill ``msg`` (a ``maglev_msgs/RawSample``) from a rig's or a board's sample.

    Parameters
    ----------
    msg : maglev_msgs.msg.RawSample
        The message to fill (its ``header`` is the caller's).
    sample : object
        ``seq``, ``period`` (s), ``current`` (A), ``hall`` (4, V), ``slider_position``
        (2, m), ``slider_velocity`` (2, m/s), ``coil_voltage`` (V), ``slider_command``
        (2, m/s), ``enabled``, ``flags``: a :class:`maglev_sim.rig.Sample` or a
        :class:`maglev_driver.core.SampleSI`.
    flags : int
        ``RawSample.FLAG_*`` bits added to the sample's own.

    Returns
    -------
    maglev_msgs.msg.RawSample
        ``msg``.
    """
    msg.seq = sample.seq
    msg.period = sample.period
    msg.current = sample.current
    msg.hall = sample.hall
    msg.slider_position = sample.slider_position
    msg.slider_velocity = sample.slider_velocity
    msg.coil_voltage = sample.coil_voltage
    msg.slider_command = sample.slider_command
    msg.enabled = sample.enabled
    msg.flags = sample.flags | flags
    return msg

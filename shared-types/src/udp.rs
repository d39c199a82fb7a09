//! UDP with kernel receive stamps, for the two ends of the C4G link (process `main`s only, as
//! they read the clock): a datagram carries when it reached the socket, not when its process got
//! round to reading it. The simulated C4G judges a reply's deadline by it, as a real C4G judges
//! it on its own real-time receive; the controller measures its reply latency from it, wake-up
//! included. (The kernel turns the stamping on a moment after the first socket asks for it; the
//! first datagrams may still be stamped when they are read.)

use std::io;
use std::io::IoSliceMut;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

use nix::sys::socket::{
    ControlMessageOwned, MsgFlags, SockaddrStorage, recvmsg, setsockopt, sockopt,
};
use nix::sys::time::TimeSpec;

use crate::clock::{monotonic_nanos, realtime_minus_monotonic_nanos, timespec_nanos};

/// A UDP socket whose datagrams carry the kernel's arrival time.
pub struct StampedSocket {
    socket: UdpSocket,
    /// Space for one `SCM_TIMESTAMPNS` control message, allocated once.
    control: Vec<u8>,
}

/// One datagram read from a [`StampedSocket`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Datagram {
    /// Bytes written to the buffer.
    pub len: usize,
    /// Its sender.
    pub from: SocketAddr,
    /// When the kernel received it, on CLOCK_MONOTONIC (ns); `read_nanos` where the kernel
    /// gave no stamp.
    pub arrival_nanos: u64,
    /// When it was read, on CLOCK_MONOTONIC (ns).
    pub read_nanos: u64,
}

impl StampedSocket {
    /// `socket` with receive stamps on; its blocking mode and read time-out stay as they are.
    pub fn new(socket: UdpSocket) -> io::Result<Self> {
        setsockopt(&socket, sockopt::ReceiveTimestampns, &true)?;
        Ok(Self {
            socket,
            control: nix::cmsg_space!(TimeSpec),
        })
    }

    /// The socket, for sending.
    pub fn socket(&self) -> &UdpSocket {
        &self.socket
    }

    /// The next datagram into `buffer`, waiting as the socket's mode says (`WouldBlock` when
    /// none is waiting on a non-blocking socket or the read time-out passes).
    pub fn receive(&mut self, buffer: &mut [u8]) -> io::Result<Datagram> {
        let mut iov = [IoSliceMut::new(buffer)];
        let message = recvmsg::<SockaddrStorage>(
            self.socket.as_raw_fd(),
            &mut iov,
            Some(&mut self.control),
            MsgFlags::empty(),
        )?;
        let read_nanos = monotonic_nanos();
        // The kernel stamps on CLOCK_REALTIME: carried over to CLOCK_MONOTONIC by the offset
        // between the two clocks now, which only a step of the wall clock in between upsets.
        let stamp = message
            .cmsgs()
            .ok()
            .into_iter()
            .flatten()
            .find_map(|control| match control {
                ControlMessageOwned::ScmTimestampns(stamp) => Some(stamp),
                _ => None,
            });
        let arrival_nanos = match stamp {
            Some(stamp) => {
                let offset = realtime_minus_monotonic_nanos();
                let arrival = timespec_nanos(&stamp) as i128 - offset;
                arrival.clamp(0, read_nanos as i128) as u64
            }
            None => read_nanos,
        };
        let from = message
            .address
            .and_then(
                |address| match (address.as_sockaddr_in(), address.as_sockaddr_in6()) {
                    (Some(v4), _) => Some(SocketAddr::from(*v4)),
                    (_, Some(v6)) => Some(SocketAddr::from(*v6)),
                    _ => None,
                },
            )
            .ok_or_else(|| io::Error::other("a datagram without an IP sender"))?;
        Ok(Datagram {
            len: message.bytes,
            from,
            arrival_nanos,
            read_nanos,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_datagram_read_late_carries_the_time_it_arrived() {
        let mut sut = bound();
        let target = sut.socket().local_addr().unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        wait_for_stamping(&mut sut, &sender);
        let before = monotonic_nanos();
        sender.send_to(b"reply", target).unwrap();
        let after = monotonic_nanos();
        // A reader held up for 50 ms, as a preempted C4G emulator would be.
        std::thread::sleep(Duration::from_millis(50));
        let read_from = monotonic_nanos();

        let mut buffer = [0_u8; 16];
        let datagram = sut.receive(&mut buffer).unwrap();

        assert_eq!(&buffer[..datagram.len], b"reply");
        assert_eq!(datagram.from, sender.local_addr().unwrap());
        // Loopback delivers within the send; a millisecond covers the two clocks' readings.
        assert!(datagram.arrival_nanos + 1_000_000 >= before);
        assert!(datagram.arrival_nanos <= after + 1_000_000);
        assert!(datagram.arrival_nanos < read_from);
        assert!(datagram.read_nanos >= read_from);
    }

    fn bound() -> StampedSocket {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.set_nonblocking(true).unwrap();
        StampedSocket::new(socket).unwrap()
    }

    /// The kernel turns receive stamping on a moment after the first socket asks for it (until
    /// then it stamps at the read): probes until a probe read 20 ms late shows its arrival.
    fn wait_for_stamping(sut: &mut StampedSocket, sender: &UdpSocket) {
        let target = sut.socket().local_addr().unwrap();
        let mut buffer = [0_u8; 16];
        for _ in 0..250 {
            sender.send_to(b"probe", target).unwrap();
            std::thread::sleep(Duration::from_millis(20));
            let read_from = monotonic_nanos();
            let probe = sut.receive(&mut buffer).unwrap();
            if probe.arrival_nanos + 10_000_000 < read_from {
                return;
            }
        }
        panic!("the kernel never stamped a datagram on arrival");
    }

    #[test]
    fn an_empty_socket_would_block() {
        let mut sut = bound();
        let mut buffer = [0_u8; 16];
        let error = sut.receive(&mut buffer).unwrap_err();
        assert_eq!(error.kind(), io::ErrorKind::WouldBlock);
    }
}

//! The bytes under the link: UDP (out to a peer, or in from whoever sends), TCP out, serial.
//! Each opens with a clear error, reads with a timeout (so the reader thread can stop) and counts
//! the bytes it reads (those the MAVLink decoder then drops are the link's "malformed" figure).
//! One MAVLink frame per UDP datagram out.

use crate::{Error, Result};
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long a read waits before the reader looks at its stop flag.
pub const READ_TIMEOUT: Duration = Duration::from_millis(100);
/// How long `tcpout` waits for the connection.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);
/// How long a write may block (a stalled TCP peer or a full serial buffer) before it fails.
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(500);

/// The receiving half; counts what it reads.
pub struct Rx {
    inner: RxKind,
    /// Bytes read so far.
    pub bytes: Arc<AtomicU64>,
}

enum RxKind {
    /// With the peer's address to learn (udpin) or not (udpout: the socket is connected).
    Udp(UdpSocket, Option<Arc<Mutex<Option<SocketAddr>>>>),
    Tcp(TcpStream),
    Serial(Box<dyn serialport::SerialPort>),
}

/// The sending half.
pub enum Tx {
    /// `peer` None: connected (udpout); else the last sender's address (udpin), nothing sent before one.
    Udp(UdpSocket, Option<Arc<Mutex<Option<SocketAddr>>>>),
    /// TCP.
    Tcp(TcpStream),
    /// Serial.
    Serial(Box<dyn serialport::SerialPort>),
}

impl Read for Rx {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = match &mut self.inner {
            RxKind::Udp(s, learn) => {
                let (n, from) = s.recv_from(buf)?;
                if let Some(peer) = learn {
                    *peer.lock().unwrap_or_else(|p| p.into_inner()) = Some(from);
                }
                n
            }
            RxKind::Tcp(s) => match s.read(buf)? {
                0 => return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "the TCP peer closed the connection")),
                n => n,
            },
            RxKind::Serial(p) => p.read(buf)?,
        };
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

impl Tx {
    /// Sends one frame; Ok(false) when there is no peer to send to yet (udpin before any packet).
    pub fn send_frame(&mut self, frame: &[u8]) -> io::Result<bool> {
        match self {
            Tx::Udp(s, None) => s.send(frame).map(|_| true),
            Tx::Udp(s, Some(peer)) => match *peer.lock().unwrap_or_else(|p| p.into_inner()) {
                Some(to) => s.send_to(frame, to).map(|_| true),
                None => Ok(false),
            },
            Tx::Tcp(s) => s.write_all(frame).map(|_| true),
            Tx::Serial(p) => p.write_all(frame).and_then(|_| p.flush()).map(|_| true),
        }
    }
}

fn bad_address(address: &str, why: &str) -> Error {
    Error::InvalidArgument(format!(
        "--mavlink {address}: {why} (expected udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD)"
    ))
}

fn resolve(address: &str, host_port: &str) -> Result<SocketAddr> {
    if !host_port.rsplit_once(':').is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok()) {
        return Err(bad_address(address, "expected HOST:PORT with a port number"));
    }
    let addrs = host_port.to_socket_addrs().map_err(|e| bad_address(address, &format!("cannot resolve '{host_port}': {e}")))?;
    addrs.into_iter().next().ok_or_else(|| bad_address(address, &format!("'{host_port}' resolves to no address")))
}

fn link_error(address: &str, what: &str, e: io::Error) -> Error {
    Error::Io { path: format!("mavlink {address}").into(), source: io::Error::new(e.kind(), format!("{what}: {e}")) }
}

/// Opens what an address names: a malformed address, a port that cannot be bound, a TCP peer
/// that refuses, a serial device that cannot be opened is an error naming it.
pub fn open(address: &str) -> Result<(Rx, Tx)> {
    let (scheme, rest) = address.split_once(':').ok_or_else(|| bad_address(address, "no scheme"))?;
    let sock = |e| link_error(address, "socket", e);
    let (rx, tx) = match scheme {
        "udpout" => {
            let dest = resolve(address, rest)?;
            let any: SocketAddr = if dest.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { (std::net::Ipv6Addr::UNSPECIFIED, 0).into() };
            let s = UdpSocket::bind(any).map_err(|e| link_error(address, "cannot open a UDP socket", e))?;
            // Connected: an ICMP "port unreachable" comes back as a read error (the user is told).
            s.connect(dest).map_err(|e| link_error(address, "cannot reach", e))?;
            s.set_read_timeout(Some(READ_TIMEOUT)).map_err(sock)?;
            (RxKind::Udp(s.try_clone().map_err(sock)?, None), Tx::Udp(s, None))
        }
        "udpin" => {
            let at = resolve(address, rest)?;
            let s = UdpSocket::bind(at).map_err(|e| link_error(address, &format!("cannot listen on {at}"), e))?;
            s.set_read_timeout(Some(READ_TIMEOUT)).map_err(sock)?;
            let peer = Arc::new(Mutex::new(None));
            (RxKind::Udp(s.try_clone().map_err(sock)?, Some(peer.clone())), Tx::Udp(s, Some(peer)))
        }
        "tcpout" => {
            let dest = resolve(address, rest)?;
            let s = TcpStream::connect_timeout(&dest, CONNECT_TIMEOUT)
                .map_err(|e| link_error(address, &format!("cannot connect to {dest}"), e))?;
            s.set_read_timeout(Some(READ_TIMEOUT)).map_err(sock)?;
            s.set_write_timeout(Some(WRITE_TIMEOUT)).map_err(sock)?;
            let _ = s.set_nodelay(true);
            (RxKind::Tcp(s.try_clone().map_err(sock)?), Tx::Tcp(s))
        }
        "serial" => {
            let (device, baud) = rest.rsplit_once(':').ok_or_else(|| bad_address(address, "expected serial:DEVICE:BAUD"))?;
            let baud: u32 =
                baud.parse().ok().filter(|b| *b > 0).ok_or_else(|| bad_address(address, &format!("baud rate '{baud}' is not a number")))?;
            let port = serialport::new(device, baud)
                .timeout(READ_TIMEOUT)
                .open()
                .map_err(|e| link_error(address, &format!("cannot open serial device {device}"), io::Error::other(e.to_string())))?;
            let writer = port.try_clone().map_err(|e| link_error(address, "serial", io::Error::other(e.to_string())))?;
            (RxKind::Serial(port), Tx::Serial(writer))
        }
        _ => return Err(bad_address(address, &format!("unknown scheme '{scheme}'"))),
    };
    Ok((Rx { inner: rx, bytes: Arc::new(AtomicU64::new(0)) }, tx))
}

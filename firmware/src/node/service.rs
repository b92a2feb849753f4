//! The record transfer of a [`Node`] (protocol `can::transfer`): upload of the record, the
//! service mode that unlocks a download, the download itself, commit to flash and read-back.

use super::*;

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    pub(super) fn respond(&mut self, r: Response) {
        if let Some(a) = self.address {
            self.send(&Message::Response(a, r), false);
        }
    }

    pub(super) fn abort(&mut self, code: AbortCode) {
        self.upload = None;
        self.download = None;
        self.respond(Response::Abort { code });
    }

    pub(super) fn lock_service(&mut self) {
        self.service = false;
        self.download = None;
        self.staged = None;
    }

    pub(super) fn record_crc(&self) -> u32 {
        if self.record_len == 0 {
            0
        } else {
            transfer_crc(self.record_bytes())
        }
    }

    pub(super) fn on_request(&mut self, r: Request) {
        let bs_max = self.cfg.block_size.clamp(1, transfer::MAX_BLOCK_SIZE);
        match r {
            Request::UploadInit { block_size } => {
                if self.record_len == 0 {
                    return self.abort(AbortCode::LENGTH);
                }
                let bs = block_size.min(bs_max);
                self.upload = Some(Upload { base: 0, block_size: bs, sent: 0, next: 1 });
                self.respond(Response::UploadInitAck { len: self.record_len as u16, block_size: bs });
            }
            Request::BlockAck { ack_seq, block_size } => {
                let Some(mut u) = self.upload else { return self.abort(AbortCode::UNKNOWN_COMMAND) };
                if ack_seq > u.sent {
                    return self.abort(AbortCode::SEQUENCE);
                }
                u.base += ack_seq as usize;
                u.block_size = block_size.min(bs_max);
                let total = self.record_len.div_ceil(SEGMENT_DATA);
                if u.base >= total {
                    self.upload = None;
                    let crc = self.record_crc();
                    self.respond(Response::UploadEnd { crc });
                } else {
                    u.sent = (total - u.base).min(u.block_size as usize) as u8;
                    u.next = 1;
                    self.upload = Some(u);
                }
            }
            Request::DownloadInit { len, block_size } => {
                if !self.service {
                    return self.abort(AbortCode::READ_ONLY);
                }
                if self.nmt != NmtState::PreOperational {
                    return self.abort(AbortCode::STATE);
                }
                if len as usize > Self::record_capacity() {
                    return self.abort(AbortCode::OUT_OF_MEMORY);
                }
                if len == 0 {
                    return self.abort(AbortCode::LENGTH);
                }
                let bs = block_size.min(bs_max);
                self.staged = None;
                self.download =
                    Some(Download { len: len as usize, received: 0, block_size: bs, last_good: 0, done: false });
                self.respond(Response::DownloadInitAck { block_size: bs });
            }
            Request::DownloadEnd { crc } => {
                let Some(d) = self.download else { return self.abort(AbortCode::UNKNOWN_COMMAND) };
                if !d.done {
                    return self.abort(AbortCode::LENGTH);
                }
                let bytes = &self.stage.0[..d.len];
                if transfer_crc(bytes) != crc {
                    return self.abort(AbortCode::CRC);
                }
                match load_record(bytes) {
                    Ok(rec) if rec.identity.serial == self.serial => {}
                    _ => return self.abort(AbortCode::INVALID_RECORD),
                }
                self.download = None;
                self.staged = Some((d.len, crc));
                self.respond(Response::DownloadEndAck { crc });
            }
            Request::ServiceUnlock { key } => {
                if !service_unlock_allowed(self.nmt, self.drive) || self.stop.is_some() {
                    return self.abort(AbortCode::STATE);
                }
                if key != service_key(self.serial) {
                    return self.abort(AbortCode::ACCESS);
                }
                self.service = true;
                let crc = self.record_crc();
                self.respond(Response::ServiceAck { op: ServiceOp::Unlock, revision: self.revision, crc });
            }
            Request::ServiceCommit { crc } => {
                if !self.service {
                    return self.abort(AbortCode::READ_ONLY);
                }
                if self.nmt != NmtState::PreOperational || self.under_torque() {
                    return self.abort(AbortCode::STATE);
                }
                let Some((len, staged_crc)) = self.staged else { return self.abort(AbortCode::STATE) };
                if crc != staged_crc {
                    return self.abort(AbortCode::CRC);
                }
                match self.commit(len) {
                    Ok(()) => {
                        self.staged = None;
                        let crc = self.record_crc();
                        self.respond(Response::ServiceAck { op: ServiceOp::Commit, revision: self.revision, crc });
                    }
                    Err(_) => self.abort(AbortCode::STORE),
                }
            }
            Request::ServiceLock => {
                self.lock_service();
                let crc = self.record_crc();
                self.respond(Response::ServiceAck { op: ServiceOp::Lock, revision: self.revision, crc });
            }
            Request::Abort { .. } => {
                self.upload = None;
                self.download = None;
            }
        }
    }

    /// Writes the staged record to flash and reads it back into the record buffer; `Ok` only if
    /// the bytes read back equal the staged ones and pass [`load_record`].
    pub(super) fn commit(&mut self, len: usize) -> Result<(), StoreError> {
        self.upload = None;
        let written = self.store.write(Key::Record, &self.stage.0[..len], &mut self.record.0);
        // Whatever happened, the RAM copy is what the flash now holds.
        self.load_record_from_flash();
        written?;
        if self.record_bytes() != &self.stage.0[..len] || self.record_state != RecordState::Valid {
            return Err(StoreError::Flash);
        }
        Ok(())
    }

    pub(super) fn on_download_segment(&mut self, seg: &Segment) {
        let Some(mut d) = self.download else { return };
        if seg.seq == 0 || seg.seq > d.block_size {
            return self.abort(AbortCode::SEQUENCE);
        }
        if !d.done && seg.seq == d.last_good + 1 {
            let Some(bytes) = seg.record_bytes(d.received, d.len) else {
                return self.abort(AbortCode::LENGTH);
            };
            let end = d.received + bytes.len();
            self.stage.0[d.received..end].copy_from_slice(bytes);
            d.received = end;
            d.last_good = seg.seq;
            d.done = seg.last;
        }
        let ack = (seg.seq == d.block_size || seg.last).then_some(d.last_good);
        if ack.is_some() {
            d.last_good = 0;
        }
        self.download = Some(d);
        if let Some(ack_seq) = ack {
            self.respond(Response::BlockAck { ack_seq, block_size: d.block_size });
        }
    }

    /// Queues the segments of the current upload block while the transmit queue has room.
    pub(super) fn pump_upload(&mut self) {
        let Some(address) = self.address else { return };
        while let Some(mut u) = self.upload {
            if u.next > u.sent || self.tx.is_full() {
                return;
            }
            let i = u.base + u.next as usize - 1;
            let start = i * SEGMENT_DATA;
            let end = (start + SEGMENT_DATA).min(self.record_len);
            let Ok(data) = heapless::Vec::from_slice(&self.record.0[start..end]) else { return };
            let seg = Segment { seq: u.next, last: end == self.record_len, data };
            u.next += 1;
            self.upload = Some(u);
            self.send(&Message::UploadSegment(address, seg), false);
        }
    }
}

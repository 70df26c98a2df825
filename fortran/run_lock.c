/* run_lock: the folder lock of a run (starcrash.lock), for starcrash.x (fortran/run_lock.f90).
 *
 * The protocol, shared with the Python driver (python/starcrash/runlock.py), README
 * "One run per folder":
 *  1. open starcrash.lock (O_RDWR | O_CREAT | O_CLOEXEC, 0644);
 *  2. flock(LOCK_EX | LOCK_NB) on it. EWOULDBLOCK: another run holds it -> refused, the
 *     holder's line is read from the file. Held: fstat(fd) and stat(path) must name the same
 *     file (a run that just ended may have unlinked it between our open and our flock: then
 *     start again);
 *  3. the holder line 'host=H pid=P started=ISO-8601 entry=E' replaces the contents
 *     (written after the lock is held, fsync'ed);
 *  4. the lock is kept for the whole run; at exit (atexit, also after STOP) the file is
 *     unlinked while still locked, then closed. kill -9 leaves the file but no lock (the
 *     kernel drops flock locks with the last descriptor): the next run takes it over and
 *     notes the earlier holder.
 * Where flock(2) is not available (ENOLCK, ENOSYS, EOPNOTSUPP: some network file systems),
 * or with STARCRASH_LOCK=hostpid (file systems whose locks are node-local: NFS mounted with
 * nolock, Lustre with localflock), the holder line decides as well: a line of this host
 * whose pid is alive, or any line of another host, refuses the run (another host's pid cannot
 * be checked; the message says to delete the file if that run has ended).
 *
 * sc_lock_acquire returns 0 (held; info: the line of an earlier holder that did not remove
 * the file, or ""), 1 (refused: another run; info: its holder line, or "" when unknown),
 * 2 (refused by the host+pid check for another host; info: the line), 3 (error; info:
 * the reason). info is NUL-terminated, at most info_len - 1 characters.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static int lock_fd = -1;
static char lock_path[4096];
static int registered = 0;

static void copy_out(char *info, int info_len, const char *text) {
  if (info_len <= 0) return;
  strncpy(info, text, (size_t)info_len - 1);
  info[info_len - 1] = '\0';
}

/* The holder line of the file (first line, without the newline). */
static void read_line(int fd, char *buf, size_t len) {
  ssize_t n = pread(fd, buf, len - 1, 0);
  if (n < 0) n = 0;
  buf[n] = '\0';
  buf[strcspn(buf, "\n")] = '\0';
}

/* host and pid of a holder line; 0 when the line has none */
static int parse_line(const char *line, char *host, size_t hlen, long *pid) {
  const char *h = strstr(line, "host="), *p = strstr(line, "pid=");
  size_t k;
  if (h == NULL || p == NULL) return 0;
  h += 5;
  k = strcspn(h, " ");
  if (k >= hlen) k = hlen - 1;
  memcpy(host, h, k);
  host[k] = '\0';
  *pid = strtol(p + 4, NULL, 10);
  return *pid > 0;
}

static int pid_alive(long pid) { return kill((pid_t)pid, 0) == 0 || errno == EPERM; }

void sc_lock_release(void) {
  struct stat a, b;
  if (lock_fd < 0) return;
  /* unlink only our own file (while the lock is still held) */
  if (fstat(lock_fd, &a) == 0 && stat(lock_path, &b) == 0 && a.st_dev == b.st_dev &&
      a.st_ino == b.st_ino)
    unlink(lock_path);
  close(lock_fd);
  lock_fd = -1;
}

int sc_lock_acquire(const char *path, const char *entry, int hostpid, char *info, int info_len) {
  char line[1024], host[256], oldhost[256], text[1200], stamp[64];
  long oldpid = 0;
  int fd = -1, attempt, os_lock = 0;
  struct stat a, b;
  time_t now;
  struct tm tmv;

  copy_out(info, info_len, "");
  if (lock_fd >= 0) return 0;
  if (strlen(path) >= sizeof lock_path) {
    copy_out(info, info_len, "path too long");
    return 3;
  }
  if (gethostname(host, sizeof host) != 0) strcpy(host, "unknown");
  host[sizeof host - 1] = '\0';
  for (attempt = 0; attempt < 20; attempt++) {
    fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) {
      snprintf(text, sizeof text, "cannot open: %s", strerror(errno));
      copy_out(info, info_len, text);
      return 3;
    }
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
      if (errno == EWOULDBLOCK || errno == EAGAIN || errno == EINTR) {
        read_line(fd, line, sizeof line);
        close(fd);
        copy_out(info, info_len, line);
        return 1;
      }
      os_lock = 0;  /* no OS locks on this file system: the host+pid check alone */
      break;
    }
    if (fstat(fd, &a) == 0 && stat(path, &b) == 0 && a.st_dev == b.st_dev && a.st_ino == b.st_ino) {
      os_lock = 1;
      break;
    }
    close(fd);  /* unlinked by the run that held it: open the new one */
    fd = -1;
  }
  if (fd < 0) {
    copy_out(info, info_len, "the lock file keeps being replaced");
    return 3;
  }
  read_line(fd, line, sizeof line);
  if ((!os_lock || hostpid) && parse_line(line, oldhost, sizeof oldhost, &oldpid)) {
    if (strcmp(oldhost, host) == 0) {
      if (oldpid != (long)getpid() && pid_alive(oldpid)) {
        close(fd);
        copy_out(info, info_len, line);
        return 1;
      }
    } else {
      close(fd);
      copy_out(info, info_len, line);
      return 2;
    }
  }
  copy_out(info, info_len, line);  /* an earlier holder that did not remove the file */
  now = time(NULL);
  gmtime_r(&now, &tmv);
  strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", &tmv);
  snprintf(text, sizeof text, "host=%s pid=%ld started=%s entry=%s\n", host, (long)getpid(),
           stamp, entry);
  if (ftruncate(fd, 0) != 0 || pwrite(fd, text, strlen(text), 0) != (ssize_t)strlen(text)) {
    snprintf(text, sizeof text, "cannot write: %s", strerror(errno));
    close(fd);
    copy_out(info, info_len, text);
    return 3;
  }
  (void)fsync(fd);
  lock_fd = fd;
  strcpy(lock_path, path);
  if (!registered) {
    atexit(sc_lock_release);
    registered = 1;
  }
  return 0;
}

! vortex_fmm.f90: Fortran 2003 interfaces (iso_c_binding) to the C interface of vortex-fmm
! (vortex_fmm.h). Arrays are passed as in C: positions x(3, n), strengths alpha(3, n), velocity
! u(3, m), gradient g(3, 3, m) with g(j, i, t) = du_i/dx_j. Optional arrays are c_null_ptr.
module vortex_fmm
    use, intrinsic :: iso_c_binding
    implicit none
    private :: c_char

    integer(c_int32_t), parameter :: VFMM_OK = 0, VFMM_ERR_NULL_POINTER = 1, VFMM_ERR_NON_FINITE = 2, &
        VFMM_ERR_INVALID_CORE_SIZE = 3, VFMM_ERR_INVALID_PARAMS = 4, VFMM_ERR_INVALID_IMAGES = 5, &
        VFMM_ERR_UNKNOWN_KERNEL = 6, VFMM_ERR_LENGTH_MISMATCH = 7, VFMM_ERR_OUT_OF_RANGE = 8, &
        VFMM_ERR_ALIASING = 9, VFMM_ERR_INVALID_HANDLE = 10, VFMM_ERR_INTERNAL = 99
    integer(c_int32_t), parameter :: VFMM_MAX_THREADS = 4096
    integer(c_int32_t), parameter :: VFMM_KERNEL_SINGULAR = 0, VFMM_KERNEL_GAUSSIAN = 1, &
        VFMM_KERNEL_ROSENHEAD_MOORE = 2, VFMM_KERNEL_WINCKELMANS_LEONARD = 3

    type, bind(c) :: vfmm_options
        integer(c_int32_t) :: order
        real(c_double) :: theta
        integer(c_int32_t) :: leaf_size
        real(c_double) :: tol
        integer(c_int32_t) :: threads
        real(c_double) :: singular_tol
    end type

    type, bind(c) :: vfmm_stats
        real(c_double) :: t_total_s
        integer(c_int32_t) :: order
        real(c_double) :: theta
        integer(c_int32_t) :: leaf_size
        integer(c_int64_t) :: n_m2l, n_p2p_pairs
        real(c_double) :: est_err_u, est_err_gradu
        integer(c_int32_t) :: est_met
        real(c_double) :: singular_tol
    end type

    interface
        function vfmm_default_options() bind(c)
            import :: vfmm_options
            type(vfmm_options) :: vfmm_default_options
        end function
        function vfmm_create(kernel, core_size, options, out) bind(c)
            import :: c_int32_t, c_double, c_ptr, vfmm_options
            integer(c_int32_t), value :: kernel
            real(c_double), value :: core_size
            type(vfmm_options), intent(in) :: options
            type(c_ptr), intent(out) :: out
            integer(c_int32_t) :: vfmm_create
        end function
        subroutine vfmm_free(fmm) bind(c)
            import :: c_ptr
            type(c_ptr), value :: fmm
        end subroutine
        function vfmm_evaluate(fmm, n, positions, alpha, source, dipole, m, targets, images, velocity, gradient) bind(c)
            import :: c_int32_t, c_size_t, c_ptr
            type(c_ptr), value :: fmm, positions, alpha, source, dipole, targets, images, velocity, gradient
            integer(c_size_t), value :: n, m
            integer(c_int32_t) :: vfmm_evaluate
        end function
        function vfmm_direct(kernel, core_size, threads, n, positions, alpha, source, dipole, m, targets, images, &
                velocity, gradient) bind(c)
            import :: c_int32_t, c_size_t, c_double, c_ptr
            integer(c_int32_t), value :: kernel, threads
            real(c_double), value :: core_size
            integer(c_size_t), value :: n, m
            type(c_ptr), value :: positions, alpha, source, dipole, targets, images, velocity, gradient
            integer(c_int32_t) :: vfmm_direct
        end function
        function vfmm_evaluate_cores(fmm, n, positions, alpha, source, dipole, core_sizes, m, targets, images, &
                velocity, gradient) bind(c)
            import :: c_int32_t, c_size_t, c_ptr
            type(c_ptr), value :: fmm, positions, alpha, source, dipole, core_sizes, targets, images, velocity, gradient
            integer(c_size_t), value :: n, m
            integer(c_int32_t) :: vfmm_evaluate_cores
        end function
        function vfmm_direct_cores(kernel, core_size, threads, n, positions, alpha, source, dipole, core_sizes, m, &
                targets, images, velocity, gradient) bind(c)
            import :: c_int32_t, c_size_t, c_double, c_ptr
            integer(c_int32_t), value :: kernel, threads
            real(c_double), value :: core_size
            integer(c_size_t), value :: n, m
            type(c_ptr), value :: positions, alpha, source, dipole, core_sizes, targets, images, velocity, gradient
            integer(c_int32_t) :: vfmm_direct_cores
        end function
        function vfmm_last_stats(fmm, out) bind(c)
            import :: c_int32_t, c_ptr, vfmm_stats
            type(c_ptr), value :: fmm
            type(vfmm_stats), intent(out) :: out
            integer(c_int32_t) :: vfmm_last_stats
        end function
        function vfmm_images_rotational(z, axis, origin, out) bind(c)
            import :: c_int32_t, c_double, c_ptr
            integer(c_int32_t), value :: z
            real(c_double), intent(in) :: axis(3), origin(3)
            type(c_ptr), intent(out) :: out
            integer(c_int32_t) :: vfmm_images_rotational
        end function
        subroutine vfmm_images_free(images) bind(c)
            import :: c_ptr
            type(c_ptr), value :: images
        end subroutine
        function vfmm_last_error_c() bind(c, name="vfmm_last_error")
            import :: c_ptr
            type(c_ptr) :: vfmm_last_error_c
        end function
    end interface

contains

    ! The message of the last failed call on this thread, as a Fortran string.
    function vfmm_last_error() result(msg)
        character(len=:), allocatable :: msg
        character(kind=c_char), pointer :: chars(:)
        integer :: k, length
        interface
            function strlen(s) bind(c)
                import :: c_ptr, c_size_t
                type(c_ptr), value :: s
                integer(c_size_t) :: strlen
            end function
        end interface
        length = int(strlen(vfmm_last_error_c()))
        call c_f_pointer(vfmm_last_error_c(), chars, [length])
        allocate(character(len=length) :: msg)
        do k = 1, length
            msg(k:k) = chars(k)
        end do
    end function
end module vortex_fmm
